"""The rigid-body part every vehicle kind's state starts with, and the geometry on it.

State entries 0..12 of every kind (NED position, FRD body velocity, quaternion body -> NED,
FRD body rates); a kind's own states follow (``xcell60_kernel``, ``quadrotor.dynamics_kernel``).
The cable joint is a point ``joint_offset_m`` below the c.g. on the body z axis.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nsb_transport.frames import quat_to_rotmat

I_POS = 0
I_VEL = 3
I_QUAT = 6
I_RATES = 10
RIGID_BODY_SIZE = 13


@njit(cache=True)
def joint_position_at_ned(state: np.ndarray, joint_offset_m: float) -> np.ndarray:
    """Position (3,) [m, NED] of a point ``joint_offset_m`` [m] below the c.g. on the body z axis."""
    R = quat_to_rotmat(state[I_QUAT : I_QUAT + 4])
    out = np.empty(3)
    for k in range(3):
        out[k] = state[I_POS + k] + R[k, 2] * joint_offset_m
    return out


@njit(cache=True)
def joint_velocity_at_ned(state: np.ndarray, joint_offset_m: float) -> np.ndarray:
    """Velocity (3,) [m/s, NED] of that point: R (v + omega x [0, 0, joint_offset_m])."""
    R = quat_to_rotmat(state[I_QUAT : I_QUAT + 4])
    vb0 = state[I_VEL] + state[I_RATES + 1] * joint_offset_m
    vb1 = state[I_VEL + 1] - state[I_RATES] * joint_offset_m
    vb2 = state[I_VEL + 2]
    out = np.empty(3)
    for k in range(3):
        out[k] = R[k, 0] * vb0 + R[k, 1] * vb1 + R[k, 2] * vb2
    return out


@njit(cache=True)
def normalise_quaternion(state: np.ndarray) -> None:
    """Rescale the state's quaternion to unit norm, in place (after an integration step)."""
    q = state[I_QUAT : I_QUAT + 4]
    qn = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    for i in range(4):
        state[I_QUAT + i] /= qn
