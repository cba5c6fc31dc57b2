"""Numba kernel of the X-Cell adaptation stage (paper VI-C, Fig. 4): one PID-cascade update.

``XCellAdaptation`` (the per-vehicle object, e.g. of an adaptation node) and the fused
embedded loop (``sim.fused``: ``advance_adapted``) both call ``update``, so both give the
same numbers. The loop memory and the constants are flat float arrays with the index constants
below; ``xcell_adaptation`` documents the gains.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Loop memory (MEMORY_SIZE floats per vehicle).
M_CLIMB_INTEGRAL = 0  # collective offset from the vertical integral [rad]
M_FORWARD_INTEGRAL = 1  # desired forward acceleration from the integral [m/s^2]
M_LEFT_INTEGRAL = 2  # desired leftward acceleration from the integral [m/s^2]
M_YAW_INTEGRAL = 3  # tail-pitch offset from the heading-rate integral [rad]
M_ACCEL_Z = 4  # filtered vertical acceleration [m/s^2]
M_VZ_PREV = 5  # previous vertical speed [m/s]
M_HAS_PREV = 6  # 1.0 once M_VZ_PREV holds a sample
MEMORY_SIZE = 7

# Constants (CONSTANTS_SIZE floats per vehicle).
K_CLIMB_KP, K_CLIMB_KI, K_CLIMB_KD, K_ACCEL_TAU = 0, 1, 2, 3
K_SPEED_KP, K_SPEED_KI, K_TILT_MAX = 4, 5, 6
K_ATT_KP, K_ATT_RATE_KD = 7, 8
K_YAW_KP, K_YAW_KI = 9, 10
K_COL_LIMIT, K_CYC_LIMIT, K_TAIL_LIMIT, K_INV_G = 11, 12, 13, 14
K_COL_TRIM, K_LON_TRIM, K_LAT_TRIM, K_TAIL_TRIM, K_ROLL_TRIM, K_PITCH_TRIM = 15, 16, 17, 18, 19, 20
K_ROTOR_CMD = 21
CONSTANTS_SIZE = 22


@njit(cache=True)
def _clip(value: float, limit: float) -> float:
    return limit if value > limit else -limit if value < -limit else value


@njit(cache=True)
def _winds_up(unsaturated: float, limit: float, push: float) -> bool:
    """Whether integrating a term of sign ``push`` would drive an output already beyond
    +-limit further out (conditional-integration anti-windup)."""
    return (unsaturated >= limit and push > 0.0) or (unsaturated <= -limit and push < 0.0)


@njit(cache=True)
def update(
    v_c: np.ndarray,
    vel_enu: np.ndarray,
    roll_rad: float,
    pitch_flu_rad: float,
    yaw_enu_rad: float,
    rates_flu: np.ndarray,
    memory: np.ndarray,
    k: np.ndarray,
    dt_s: float,
) -> np.ndarray:
    """One adaptation step: v_c (4,) [m/s ENU, rad/s], measured velocity (3,) [m/s ENU], FLU
    roll / pitch (pitch > 0 nose down) and ENU heading [rad], FLU body rates (3,) [rad/s] ->
    saturated commands (5,) [rad x 4, rad/s]; updates ``memory`` in place."""
    vx_c, vy_c, vz_c, yaw_rate_c = v_c[0], v_c[1], v_c[2], v_c[3]
    vx, vy, vz = vel_enu[0], vel_enu[1], vel_enu[2]
    p, q, r = rates_flu[0], rates_flu[1], rates_flu[2]

    # VI-C: command and measured velocity in the heading frame (forward, left).
    c = math.cos(yaw_enu_rad)
    s = math.sin(yaw_enu_rad)
    err_fwd = c * (vx_c - vx) + s * (vy_c - vy)
    err_left = c * (vy_c - vy) - s * (vx_c - vx)

    # Vertical speed -> collective; D on the filtered measured acceleration.
    if memory[M_HAS_PREV] != 0.0:
        raw = (vz - memory[M_VZ_PREV]) / dt_s
        memory[M_ACCEL_Z] += dt_s / (k[K_ACCEL_TAU] + dt_s) * (raw - memory[M_ACCEL_Z])
    memory[M_VZ_PREV] = vz
    memory[M_HAS_PREV] = 1.0
    err_z = vz_c - vz
    col_unsat = (
        k[K_COL_TRIM] + k[K_CLIMB_KP] * err_z + memory[M_CLIMB_INTEGRAL] - k[K_CLIMB_KD] * memory[M_ACCEL_Z]
    )
    if not _winds_up(col_unsat, k[K_COL_LIMIT], err_z):
        memory[M_CLIMB_INTEGRAL] += k[K_CLIMB_KI] * err_z * dt_s

    # Horizontal speed -> desired tilt (forward acceleration needs the nose down: FLU pitch > 0;
    # leftward acceleration needs the left side down: roll < 0).
    tilt_max = k[K_TILT_MAX]
    pitch_unsat = k[K_PITCH_TRIM] + (k[K_SPEED_KP] * err_fwd + memory[M_FORWARD_INTEGRAL]) * k[K_INV_G]
    roll_unsat = k[K_ROLL_TRIM] - (k[K_SPEED_KP] * err_left + memory[M_LEFT_INTEGRAL]) * k[K_INV_G]
    if not _winds_up(pitch_unsat, tilt_max, err_fwd):
        memory[M_FORWARD_INTEGRAL] += k[K_SPEED_KI] * err_fwd * dt_s
    if not _winds_up(roll_unsat, tilt_max, -err_left):
        memory[M_LEFT_INTEGRAL] += k[K_SPEED_KI] * err_left * dt_s
    pitch_des = _clip(pitch_unsat, tilt_max)
    roll_des = _clip(roll_unsat, tilt_max)

    # Attitude P + rate term -> cyclic (nose down needs negative longitudinal cyclic).
    lon_unsat = k[K_LON_TRIM] - k[K_ATT_KP] * (pitch_des - pitch_flu_rad) + k[K_ATT_RATE_KD] * q
    lat_unsat = k[K_LAT_TRIM] + k[K_ATT_KP] * (roll_des - roll_rad) - k[K_ATT_RATE_KD] * p

    # Heading rate (Z-Y-X Euler kinematics) -> tail pitch (a faster left turn needs less pitch).
    heading_rate = (q * math.sin(roll_rad) + r * math.cos(roll_rad)) / math.cos(pitch_flu_rad)
    err_yaw = yaw_rate_c - heading_rate
    tail_unsat = k[K_TAIL_TRIM] - k[K_YAW_KP] * err_yaw - memory[M_YAW_INTEGRAL]
    if not _winds_up(tail_unsat, k[K_TAIL_LIMIT], -err_yaw):
        memory[M_YAW_INTEGRAL] += k[K_YAW_KI] * err_yaw * dt_s

    out = np.empty(5)
    out[0] = _clip(col_unsat, k[K_COL_LIMIT])
    out[1] = _clip(lon_unsat, k[K_CYC_LIMIT])
    out[2] = _clip(lat_unsat, k[K_CYC_LIMIT])
    out[3] = _clip(tail_unsat, k[K_TAIL_LIMIT])
    out[4] = k[K_ROTOR_CMD]
    return out
