"""The rigid-body part every vehicle kind's state starts with, the geometry on it, and what
the testbed's fused loop shares between kinds: the health codes and the observation columns.

State entries 0..12 of every kind (NED position, FRD body velocity, quaternion body -> NED,
FRD body rates); a kind's own states follow (``xcell60.dynamics_kernel``,
``quadrotor.dynamics_kernel``). The cable joint is a point ``joint_offset_m`` below the c.g. on
the body z axis.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nsb_transport.frames import (
    ned_to_enu,
    quat_ned_frd_to_enu_flu,
    quat_to_euler,
    quat_to_rotmat,
    yaw_ned_to_enu,
)

I_POS = 0
I_VEL = 3
I_QUAT = 6
I_RATES = 10
RIGID_BODY_SIZE = 13

# Health codes of a vehicle state (0 = healthy), as each kind's ``loop_kernel.health`` returns
# them; the testbed adds the cable and payload codes (``sim.testbed_kernel``).
HEALTH_OK = 0
HEALTH_VEHICLE_NOT_FINITE = 1
HEALTH_VEHICLE_SPEED = 2
HEALTH_VEHICLE_RATE = 3
HEALTH_ROTOR_SPEED = 4
HEALTH_VEHICLE_GROUND = 8
# Entries of the health limits (``sim.testbed.TestbedParams.limits``).
LIMIT_SPEED = 0  # max c.g. speed [m/s]
LIMIT_RATE = 1  # max body rate [rad/s]
LIMIT_ROTOR_MIN = 2  # min main-rotor speed [rad/s] (kinds with one)
LIMIT_ROTOR_MAX = 3  # max main-rotor speed [rad/s]
LIMIT_STRETCH = 4  # max cable link stretch ratio
LIMIT_GROUND = 5  # ground height [m, ENU]

# Columns of a vehicle's world-frame observation (each kind's ``loop_kernel.observe``).
OBS_POS = 0  # c.g. position (3) [m, ENU]
OBS_VEL = 3  # c.g. velocity (3) [m/s, ENU]
OBS_EULER_NED = 6  # roll, pitch, yaw (3) [rad] of the FRD body in NED
OBS_YAW_ENU = 9  # heading from +x, counter-clockwise [rad]
OBS_RATES_FLU = 10  # body rates (3) [rad/s] in FLU axes
OBS_ROTOR = 13  # rotor speed [rad/s] (the X-Cell's main rotor; a multirotor's mean)
OBS_QUAT_ENU = 14  # attitude (4), scalar-first quaternion FLU body -> ENU
OBS_JOINT_ENU = 18  # position (3) [m, ENU] of the cable joint under the c.g.
OBS_SIZE = 21


@njit(cache=True)
def rigid_body_health(state: np.ndarray, limits: np.ndarray) -> int:
    """Health code of the rigid-body part of a state: finite (the whole state), above the
    ground, within the speed and body-rate limits."""
    for k in range(state.shape[0]):
        if not math.isfinite(state[k]):
            return HEALTH_VEHICLE_NOT_FINITE
    if -state[I_POS + 2] < limits[LIMIT_GROUND]:  # NED down -> ENU height of the c.g.
        return HEALTH_VEHICLE_GROUND
    u, v, w = state[I_VEL], state[I_VEL + 1], state[I_VEL + 2]
    if u * u + v * v + w * w > limits[LIMIT_SPEED] * limits[LIMIT_SPEED]:
        return HEALTH_VEHICLE_SPEED
    p, q, r = state[I_RATES], state[I_RATES + 1], state[I_RATES + 2]
    if p * p + q * q + r * r > limits[LIMIT_RATE] * limits[LIMIT_RATE]:
        return HEALTH_VEHICLE_RATE
    return HEALTH_OK


@njit(cache=True)
def observe_rigid_body(state: np.ndarray, out: np.ndarray) -> None:
    """The rigid-body columns of the observation (OBS_POS to OBS_RATES_FLU)."""
    q = state[I_QUAT : I_QUAT + 4]
    out[OBS_POS : OBS_POS + 3] = ned_to_enu(state[I_POS : I_POS + 3])
    out[OBS_VEL : OBS_VEL + 3] = ned_to_enu(quat_to_rotmat(q) @ state[I_VEL : I_VEL + 3])
    euler = quat_to_euler(q)
    out[OBS_EULER_NED : OBS_EULER_NED + 3] = euler
    out[OBS_YAW_ENU] = yaw_ned_to_enu(euler[2])
    out[OBS_RATES_FLU] = state[I_RATES]
    out[OBS_RATES_FLU + 1] = -state[I_RATES + 1]
    out[OBS_RATES_FLU + 2] = -state[I_RATES + 2]


@njit(cache=True)
def observe_pose(state: np.ndarray, out: np.ndarray, joint_offset_m: float) -> None:
    """The attitude and joint columns of the observation (OBS_QUAT_ENU, OBS_JOINT_ENU)."""
    out[OBS_QUAT_ENU : OBS_QUAT_ENU + 4] = quat_ned_frd_to_enu_flu(state[I_QUAT : I_QUAT + 4])
    out[OBS_JOINT_ENU : OBS_JOINT_ENU + 3] = ned_to_enu(joint_position_at_ned(state, joint_offset_m))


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
