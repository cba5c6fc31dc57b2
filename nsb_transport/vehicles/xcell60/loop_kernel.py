"""The X-Cell's part of the testbed's fused loop (``sim.fused``): the functions every kind's
``loop_kernel`` module provides, with the same signatures, so the generated loop calls each
kind's alike.

STATE_SIZE, CMD_SIZE: its state and command lengths; ``rk4_step``, ``joint_position_ned``: the
dynamics kernel's; ``health``: the state's health code; ``observe_one`` (the columns the
adaptation stage reads) and ``observe`` (all columns, ``rigid_body_kernel.OBS_*``);
``adaptation_update``: the adaptation kernel's ``update``. A kernel reads the first STATE_SIZE
(CMD_SIZE) entries of the rows it is given: the fleet's rows are as long as its longest kind's.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from nsb_transport.vehicles.rigid_body_kernel import (
    HEALTH_OK,
    HEALTH_ROTOR_SPEED,
    LIMIT_ROTOR_MAX,
    LIMIT_ROTOR_MIN,
    OBS_ROTOR,
    observe_pose,
    observe_rigid_body,
    rigid_body_health,
)
from nsb_transport.vehicles.xcell60.adaptation_kernel import update as adaptation_update
from nsb_transport.vehicles.xcell60.dynamics_kernel import (
    CMD_SIZE,
    I_OMEGA,
    STATE_SIZE,
    joint_position_ned,
    rk4_step,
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
    """Health code: the rigid body's, then the main-rotor speed within its range."""
    code = rigid_body_health(state, limits)
    if code != HEALTH_OK:
        return code
    omega = state[I_OMEGA]
    if omega < limits[LIMIT_ROTOR_MIN] or omega > limits[LIMIT_ROTOR_MAX]:
        return HEALTH_ROTOR_SPEED
    return HEALTH_OK


@njit(cache=True)
def observe_one(state: np.ndarray, out: np.ndarray) -> None:
    """The observation columns before OBS_QUAT_ENU (what the adaptation stage reads)."""
    observe_rigid_body(state, out)
    out[OBS_ROTOR] = state[I_OMEGA]


@njit(cache=True)
def observe(state: np.ndarray, out: np.ndarray, joint_offset_m: float) -> None:
    """Every observation column; the joint ``joint_offset_m`` [m] below the c.g."""
    observe_one(state, out)
    observe_pose(state, out, joint_offset_m)
