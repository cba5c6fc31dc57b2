"""The coupled physics step of the testbed: n vehicles (RK4) and the cable/payload system
(sub-stepped, stable), exchanging the joint positions and the cable-force readings F_i.

Coupling per outer step of ``dt`` (paper VI-C: RK4 at 1 ms): each vehicle advances by RK4
holding the load force of the previous step constant; the cables then advance with their anchors
moving linearly from the old to the new joint positions, and the mean first-link force over the
sub-steps becomes the load of the next vehicle step. The loop itself (``advance``,
``advance_adapted``, ``observe``) is generated for the kinds of a fleet (``sim.fused``); this
module holds what it shares: the health codes and the cable checks.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nsb_transport.vehicles.rigid_body_kernel import (  # noqa: F401  (the testbed's health codes)
    HEALTH_OK,
    HEALTH_ROTOR_SPEED,
    HEALTH_VEHICLE_GROUND,
    HEALTH_VEHICLE_NOT_FINITE,
    HEALTH_VEHICLE_RATE,
    HEALTH_VEHICLE_SPEED,
)

# Health codes returned by ``advance`` (0 = healthy); the vehicle index is returned beside them.
# The vehicles' codes are the kinds' (``vehicles.rigid_body_kernel``).
HEALTH_CABLE_NOT_FINITE = 5
HEALTH_CABLE_STRETCH = 6
HEALTH_PAYLOAD_NOT_FINITE = 7


@njit(cache=True)
def cable_health(
    anchor_pos: np.ndarray,
    mass_pos: np.ndarray,
    payload_pos: np.ndarray,
    rest_length_m: float,
    max_stretch_ratio: float,
) -> tuple[int, int]:
    """(health code, cable index) of the cable/payload state."""
    max_len2 = (max_stretch_ratio * rest_length_m) ** 2
    n_cables, n_masses = mass_pos.shape[0], mass_pos.shape[1]
    # Fast pass: `not d2 <= max` is also true for NaN and inf, so one comparison per link finds
    # every unhealthy cable; only then is the cause sorted out.
    healthy = True
    for c in range(n_cables):
        ax, ay, az = anchor_pos[c, 0], anchor_pos[c, 1], anchor_pos[c, 2]
        for m in range(n_masses + 1):
            if m < n_masses:
                bx, by, bz = mass_pos[c, m, 0], mass_pos[c, m, 1], mass_pos[c, m, 2]
            else:
                bx, by, bz = payload_pos[0], payload_pos[1], payload_pos[2]
            d2 = (bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2
            if not d2 <= max_len2:
                healthy = False
            ax, ay, az = bx, by, bz
    if healthy:
        return HEALTH_OK, -1
    return _cable_health_cause(anchor_pos, mass_pos, payload_pos, max_len2)


@njit(cache=True)
def _cable_health_cause(
    anchor_pos: np.ndarray, mass_pos: np.ndarray, payload_pos: np.ndarray, max_len2: float
) -> tuple[int, int]:
    """The first cause, in order payload, then each cable's links: a non-finite value or a link
    longer than sqrt(max_len2) [m]."""
    for a in range(3):
        if not math.isfinite(payload_pos[a]):
            return HEALTH_PAYLOAD_NOT_FINITE, -1
    n_cables, n_masses = mass_pos.shape[0], mass_pos.shape[1]
    for c in range(n_cables):
        prev = anchor_pos[c]
        for m in range(n_masses + 1):
            nxt = mass_pos[c, m] if m < n_masses else payload_pos
            d2 = 0.0
            for a in range(3):
                if not math.isfinite(nxt[a]):
                    return HEALTH_CABLE_NOT_FINITE, c
                d2 += (nxt[a] - prev[a]) ** 2
            if d2 > max_len2:
                return HEALTH_CABLE_STRETCH, c
            prev = nxt
    return HEALTH_OK, -1
