"""Numba kernel of the quadrotor adaptation stage: one update of the cascade velocity PI ->
thrust vector (tilt limit, thrust saturation) -> attitude P -> body-rate PI -> mixer -> motor
commands. ``adaptation`` documents the gains and is the per-vehicle object; a fused testbed loop
can call ``update`` with the same flat arrays, as it calls the X-Cell's.

Frames: the command and the measured velocity arrive in ENU, attitude as FLU Z-Y-X angles and
FLU body rates (``vehicles.adaptation.VehicleState``); the velocity loop works in the heading
frame (forward, left, up), the rate loop and the mixer in FLU body axes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nsb_transport.vehicles.quadrotor.params import ROTOR_COUNT

# Loop memory (MEMORY_SIZE floats per vehicle): integrators, then the record of the last update.
M_FORWARD_INTEGRAL = 0  # desired forward acceleration from the integral [m/s^2]
M_LEFT_INTEGRAL = 1  # desired leftward acceleration from the integral [m/s^2]
M_UP_INTEGRAL = 2  # desired upward acceleration from the integral [m/s^2]
M_RATE_INTEGRAL = 3  # desired angular acceleration from the rate integrals, FLU (3) [rad/s^2]
M_THRUST_N = 6  # collective thrust after the mixer [N]
M_ROLL_DES = 7  # desired roll, FLU [rad]
M_PITCH_DES = 8  # desired pitch, FLU (> 0 nose down) [rad]
M_RATES_DES = 9  # desired body rates, FLU (3) [rad/s]
M_TORQUE_DES = 12  # torque asked of the mixer, FLU (3) [N m]
M_ROTOR_THRUST = 15  # rotor thrusts after the mixer (4) [N]
M_SATURATED = 19  # 1.0 if the thrust vector or the mixer was limited in this update
M_MOTOR_CMD = 20  # motor commands sent (4) [-]
MEMORY_SIZE = 24

# Constants (CONSTANTS_SIZE floats per vehicle).
K_SPEED_KP, K_SPEED_KI, K_CLIMB_KP, K_CLIMB_KI, K_TILT_MAX = 0, 1, 2, 3, 4
K_ATT_KP, K_RATE_KP, K_RATE_KI, K_YAW_RATE_KP, K_YAW_RATE_KI, K_RATE_I_LIMIT = 5, 6, 7, 8, 9, 10
K_MASS, K_IXX, K_IYY, K_IZZ = 11, 12, 13, 14
K_TRIM_FORCE = 15  # trim thrust vector in the heading frame (fwd, left, up) (3) [N]
K_TRIM_TORQUE = 18  # trim rotor torque, FLU (3) [N m]
K_ROTOR_THRUST_MIN, K_ROTOR_THRUST_MAX, K_MOTOR_CONSTANT, K_IDLE_SPEED, K_MAX_SPEED = 21, 22, 23, 24, 25
K_MIX = 26  # inverse allocation (4 x 4, row-major): [T, L, M, N]_FLU -> rotor thrusts
CONSTANTS_SIZE = K_MIX + ROTOR_COUNT * 4

_YAW_BISECTIONS = 30


@njit(cache=True)
def _clip(value: float, lo: float, hi: float) -> float:
    return min(max(value, lo), hi)


@njit(cache=True)
def _spread(a: np.ndarray, b: np.ndarray, k: float) -> float:
    """Range max - min of a + k b."""
    lo = hi = a[0] + k * b[0]
    for i in range(1, a.shape[0]):
        x = a[i] + k * b[i]
        lo = min(lo, x)
        hi = max(hi, x)
    return hi - lo


@njit(cache=True)
def mix(thrust_n: float, torque_flu: np.ndarray, k: np.ndarray, rotor_thrust: np.ndarray) -> bool:
    """Rotor thrusts (4,) [N] into ``rotor_thrust`` for a collective thrust [N] and an FLU torque
    (3,) [N m], within the rotor limits: roll and pitch first, then yaw (scaled down until the
    spread fits), then the collective (shifted to fit). Returns whether anything was limited."""
    lo, hi = k[K_ROTOR_THRUST_MIN], k[K_ROTOR_THRUST_MAX]
    span = hi - lo
    collective = np.empty(ROTOR_COUNT)
    tilt = np.empty(ROTOR_COUNT)
    yaw = np.empty(ROTOR_COUNT)
    for i in range(ROTOR_COUNT):
        row = K_MIX + 4 * i
        collective[i] = k[row] * thrust_n
        tilt[i] = k[row + 1] * torque_flu[0] + k[row + 2] * torque_flu[1]
        yaw[i] = k[row + 3] * torque_flu[2]
    limited = False
    tilt_spread = _spread(tilt, yaw, 0.0)
    yaw_share = 1.0
    if tilt_spread > span:
        tilt *= span / tilt_spread
        yaw_share = 0.0
        limited = True
    elif _spread(tilt, yaw, 1.0) > span:
        low, high = 0.0, 1.0
        for _ in range(_YAW_BISECTIONS):
            mid = 0.5 * (low + high)
            if _spread(tilt, yaw, mid) > span:
                high = mid
            else:
                low = mid
        yaw_share = low
        limited = True
    top = -1e300
    bottom = 1e300
    for i in range(ROTOR_COUNT):
        rotor_thrust[i] = collective[i] + tilt[i] + yaw_share * yaw[i]
        top = max(top, rotor_thrust[i])
        bottom = min(bottom, rotor_thrust[i])
    shift = 0.0
    if top > hi:
        shift = hi - top
    elif bottom < lo:
        shift = lo - bottom
    if shift != 0.0:
        limited = True
    for i in range(ROTOR_COUNT):
        rotor_thrust[i] = _clip(rotor_thrust[i] + shift, lo, hi)
    return limited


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
    motor commands (4,) in [0, 1]; updates ``memory`` in place (the X-Cell kernel's signature)."""
    c = math.cos(yaw_enu_rad)
    s = math.sin(yaw_enu_rad)
    err_fwd = c * (v_c[0] - vel_enu[0]) + s * (v_c[1] - vel_enu[1])
    err_left = c * (v_c[1] - vel_enu[1]) - s * (v_c[0] - vel_enu[0])
    err_up = v_c[2] - vel_enu[2]

    # Velocity PI -> thrust vector around the trim one (heading frame).
    m = k[K_MASS]
    f_fwd = k[K_TRIM_FORCE] + m * (k[K_SPEED_KP] * err_fwd + memory[M_FORWARD_INTEGRAL])
    f_left = k[K_TRIM_FORCE + 1] + m * (k[K_SPEED_KP] * err_left + memory[M_LEFT_INTEGRAL])
    f_up = k[K_TRIM_FORCE + 2] + m * (k[K_CLIMB_KP] * err_up + memory[M_UP_INTEGRAL])
    thrust_min = ROTOR_COUNT * k[K_ROTOR_THRUST_MIN]
    thrust_max = ROTOR_COUNT * k[K_ROTOR_THRUST_MAX]
    # The vertical part has priority: it is bounded by the thrust range, the horizontal part by
    # the tilt limit and by what the thrust range leaves.
    up = _clip(f_up, thrust_min, thrust_max)
    vertical_limited = up != f_up
    horizontal = math.sqrt(f_fwd * f_fwd + f_left * f_left)
    horizontal_max = min(up * math.tan(k[K_TILT_MAX]), math.sqrt(thrust_max * thrust_max - up * up))
    horizontal_limited = horizontal > horizontal_max
    if horizontal_limited:
        f_fwd *= horizontal_max / horizontal
        f_left *= horizontal_max / horizontal
    norm = math.sqrt(f_fwd * f_fwd + f_left * f_left + up * up)
    b_fwd, b_left, b_up = (f_fwd / norm, f_left / norm, up / norm) if norm > 0.0 else (0.0, 0.0, 1.0)

    # Desired attitude from the thrust direction b = (cos(phi) sin(theta), -sin(phi),
    # cos(phi) cos(theta)) in the heading frame; the thrust is the vector's share along the
    # measured body z axis (less while the attitude is still turning).
    roll_des = -math.asin(_clip(b_left, -1.0, 1.0))
    pitch_des = math.atan2(b_fwd, b_up)
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_flu_rad), math.sin(pitch_flu_rad)
    thrust = _clip(f_fwd * cr * sp - f_left * sr + up * cr * cp, thrust_min, thrust_max)

    # Attitude P -> Euler-angle rates, with the commanded heading rate -> body rates (Z-Y-X).
    roll_rate = k[K_ATT_KP] * (roll_des - roll_rad)
    pitch_rate = k[K_ATT_KP] * (pitch_des - pitch_flu_rad)
    yaw_rate = v_c[3]
    rates_des = np.empty(3)
    rates_des[0] = roll_rate - sp * yaw_rate
    rates_des[1] = cr * pitch_rate + sr * cp * yaw_rate
    rates_des[2] = -sr * pitch_rate + cr * cp * yaw_rate

    # Body-rate PI -> angular acceleration -> torque around the trim torque.
    torque = np.empty(3)
    inertia = (k[K_IXX], k[K_IYY], k[K_IZZ])
    limit = k[K_RATE_I_LIMIT]
    for axis in range(3):
        kp_rate = k[K_YAW_RATE_KP] if axis == 2 else k[K_RATE_KP]
        ki_rate = k[K_YAW_RATE_KI] if axis == 2 else k[K_RATE_KI]
        err = rates_des[axis] - rates_flu[axis]
        accel = kp_rate * err + memory[M_RATE_INTEGRAL + axis]
        torque[axis] = k[K_TRIM_TORQUE + axis] + inertia[axis] * accel
        integral = memory[M_RATE_INTEGRAL + axis] + ki_rate * err * dt_s
        memory[M_RATE_INTEGRAL + axis] = _clip(integral, -limit, limit)

    rotor_thrust = np.empty(ROTOR_COUNT)
    mixer_limited = mix(thrust, torque, k, rotor_thrust)
    delivered = 0.0
    for i in range(ROTOR_COUNT):
        delivered += rotor_thrust[i]

    # Conditional integration: no integrating while the output is limited and the error would
    # push it further (the collective the mixer delivered counts for the vertical axis).
    up_blocked = (vertical_limited or delivered < thrust - 1e-9) and err_up > 0.0
    up_blocked = up_blocked or ((vertical_limited or delivered > thrust + 1e-9) and err_up < 0.0)
    if not up_blocked:
        memory[M_UP_INTEGRAL] += k[K_CLIMB_KI] * err_up * dt_s
    if not (horizontal_limited and err_fwd * f_fwd > 0.0):
        memory[M_FORWARD_INTEGRAL] += k[K_SPEED_KI] * err_fwd * dt_s
    if not (horizontal_limited and err_left * f_left > 0.0):
        memory[M_LEFT_INTEGRAL] += k[K_SPEED_KI] * err_left * dt_s

    memory[M_THRUST_N] = delivered
    memory[M_ROLL_DES] = roll_des
    memory[M_PITCH_DES] = pitch_des
    cmd = np.empty(ROTOR_COUNT)
    span = k[K_MAX_SPEED] - k[K_IDLE_SPEED]
    for axis in range(3):
        memory[M_RATES_DES + axis] = rates_des[axis]
        memory[M_TORQUE_DES + axis] = torque[axis]
    for i in range(ROTOR_COUNT):
        memory[M_ROTOR_THRUST + i] = rotor_thrust[i]
        speed = math.sqrt(rotor_thrust[i] / k[K_MOTOR_CONSTANT])
        cmd[i] = _clip((speed - k[K_IDLE_SPEED]) / span, 0.0, 1.0)
        memory[M_MOTOR_CMD + i] = cmd[i]
    memory[M_SATURATED] = 1.0 if (vertical_limited or horizontal_limited or mixer_limited) else 0.0
    return cmd
