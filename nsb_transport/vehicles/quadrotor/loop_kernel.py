"""The quadrotor's part of the testbed's fused loop (``sim.fused``): the functions every kind's
``loop_kernel`` module provides (``vehicles/xcell60/loop_kernel.py`` says which, and their
contract), with the same signatures.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from nsb_transport.vehicles.quadrotor.adaptation_kernel import update as adaptation_update
from nsb_transport.vehicles.quadrotor.dynamics_kernel import (
    CMD_SIZE,
    I_ROTOR_SPEED,
    STATE_SIZE,
    joint_position_ned,
    rk4_step,
)
from nsb_transport.vehicles.quadrotor.params import ROTOR_COUNT
from nsb_transport.vehicles.rigid_body_kernel import (
    OBS_ROTOR,
    observe_pose,
    observe_rigid_body,
    rigid_body_health,
)

__all__ = [
    "CMD_SIZE",
    "STATE_SIZE",
    "adaptation_update",
    "health",
    "joint_position_ned",
    "observe",
    "observe_one",
    "rk4_step",
]


@njit(cache=True)
def health(state: np.ndarray, limits: np.ndarray) -> int:
    """Health code of the rigid body (the motor model bounds the rotor speeds itself)."""
    return rigid_body_health(state, limits)


@njit(cache=True)
def observe_one(state: np.ndarray, out: np.ndarray) -> None:
    """The observation columns before OBS_QUAT_ENU; the rotor column is the mean rotor speed."""
    observe_rigid_body(state, out)
    total = 0.0
    for i in range(ROTOR_COUNT):
        total += state[I_ROTOR_SPEED + i]
    out[OBS_ROTOR] = total / ROTOR_COUNT


@njit(cache=True)
def observe(state: np.ndarray, out: np.ndarray, joint_offset_m: float) -> None:
    """Every observation column; the joint ``joint_offset_m`` [m] below the c.g."""
    observe_one(state, out)
    observe_pose(state, out, joint_offset_m)
