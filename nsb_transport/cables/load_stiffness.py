"""dF_i/dz_i: how much more cable force a vehicle takes per metre it rises above the others, the
stiffness S_i that the scheduled load-distribution law (7) divides by
(``ControllerParams.load_law``).

Linearised statics of the point payload on straight cables at the start geometry: cable i is a
spring of axial stiffness k_a = k / (M + 1) along its unit vector u_i (payload to anchor) with
the geometric stiffness T_i / l_i across it, K_i = k_a u_i u_i^T + (T_i / l_i) (I - u_i u_i^T).
Raising anchor j by dz moves the payload by dp = (sum_k K_k)^-1 K_j e_z dz, and the tension of
cable i changes by u_i^T K_i (delta_ij e_z dz - dp). S_i is the change of cable i's tension when
vehicle i rises by 1 m relative to the others (the zero-mean move of the formation task): for n
vertical cables k_a (1 - 1/n) n / (n - 1) = k_a. The
cables' sag is ignored: under load the chain is straight to within millimetres, and a sagging
cable is softer, so the estimate errs toward a lower loop gain.
"""

from __future__ import annotations

import numpy as np

from nsb_transport.cables.cable import (
    TABLE_I_AIR_GROUND,
    TABLE_I_CABLE,
    TABLE_I_PAYLOAD,
    straight_cable_payload,
)
from nsb_transport.cables.cable_params import AirGroundParams, CableParams, PayloadParams


def load_stiffness(
    anchor_pos_enu: np.ndarray,
    cable: CableParams = TABLE_I_CABLE,
    payload: PayloadParams = TABLE_I_PAYLOAD,
    env: AirGroundParams = TABLE_I_AIR_GROUND,
) -> np.ndarray:
    """S_i (n,) [N/m]: d|f_i| per metre of vehicle i's altitude relative to the others, for the
    payload hanging from anchors (n, 3) [m, ENU]."""
    anchors = np.asarray(anchor_pos_enu, dtype=float)
    payload_pos = straight_cable_payload(anchors, cable, payload, env)
    axial_n_m = cable.spring_rate_n_m / (cable.n_masses + 1)
    chord = anchors - payload_pos
    length_m = np.linalg.norm(chord, axis=1)
    unit = chord / length_m[:, None]
    tension_n = axial_n_m * np.maximum(length_m - cable.length_m, 0.0)
    across = np.eye(3)[None] - unit[:, :, None] * unit[:, None, :]
    stiffness = (
        axial_n_m * unit[:, :, None] * unit[:, None, :] + (tension_n / length_m)[:, None, None] * across
    )
    total = stiffness.sum(axis=0)
    up = np.array([0.0, 0.0, 1.0])
    n = len(anchors)
    # coupling[i, j] = d|f_i| / dz_j: anchor j raised moves the payload by (sum K)^-1 K_j e_z.
    coupling = np.empty((n, n))
    for j, k_j in enumerate(stiffness):
        payload_shift = np.linalg.solve(total, k_j @ up)
        for i, k_i in enumerate(stiffness):
            coupling[i, j] = unit[i] @ k_i @ ((up if i == j else 0.0) - payload_shift)
    if n == 1:
        return coupling[0]
    # The formation task moves relative altitudes (zero mean): vehicle i up by 1, the others down
    # by 1 / (n - 1) each, which for n vertical cables doubles S_i at n = 2 (factor n / (n - 1)).
    move = np.full((n, n), -1.0 / (n - 1))
    np.fill_diagonal(move, 1.0)
    return np.einsum("ij,ji->i", coupling, move)
