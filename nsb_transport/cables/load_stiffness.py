"""S_i = d|f_i|/dz_i with the payload held: how much more cable force a vehicle takes per metre it
rises, above the payload's swing and bounce modes, the stiffness that the scheduled
load-distribution law (7) divides by (``ControllerParams.load_law``).

Cable i is a straight spring of axial stiffness k_a = k / (M + 1) along its unit vector u_i
(payload to anchor) with the geometric stiffness T_i / l_i across it, at the static start
geometry (payload under straight cables, ``straight_cable_payload``): S_i = u_i^T K_i e_z =
k_a u_iz^2 + (T_i / l_i) (1 - u_iz^2). Why held: the share loop goes unstable where it meets the
payload's modes (1-2 Hz), and there the payload's inertia keeps it in place, so the cable acts
with this stiffness. In the static limit the payload moves to relieve the raised cable and the
stiffness is lower (2-10x for 2-3 vehicles or light payloads, ~2x for 4-8 vehicles), so the
loop is slower there by that factor. Scheduling by the static value instead gave limit cycles
exactly where the two differ most (a light payload on three cables: 9 N at 1.8 Hz). The
cables' sag is ignored: under load a chain is straight to within millimetres.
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
    """S_i (n,) [N/m]: d|f_i| per metre that vehicle i rises with the payload held, for the
    payload hanging from anchors (n, 3) [m, ENU]."""
    anchors = np.asarray(anchor_pos_enu, dtype=float)
    payload_pos = straight_cable_payload(anchors, cable, payload, env)
    axial_n_m = cable.spring_rate_n_m / (cable.n_masses + 1)
    chord = anchors - payload_pos
    length_m = np.linalg.norm(chord, axis=1)
    vertical = chord[:, 2] / length_m
    tension_n = axial_n_m * np.maximum(length_m - cable.length_m, 0.0)
    return axial_n_m * vertical**2 + tension_n / length_m * (1.0 - vertical**2)
