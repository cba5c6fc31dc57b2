"""Hover trim of the quadrotor: attitude and motor commands that make the state derivative zero.

Unknowns: roll, pitch and the four rotor speeds (the heading is given); equations: the three
translational and three rotational accelerations. The rotor speeds are put at the steady state
of their commands, so every derivative except the position rate vanishes. Frames as in the
kernel: NED, FRD, quaternion body -> NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import root

from nsb_transport.frames import euler_to_quat
from nsb_transport.vehicles.quadrotor import dynamics_kernel as qk
from nsb_transport.vehicles.quadrotor.params import (
    ROTOR_COUNT,
    QuadrotorParams,
    hover_rotor_speed_rad_s,
    rotor_speed_command,
)

_RESIDUAL_ROWS = np.r_[qk.I_VEL : qk.I_VEL + 3, qk.I_RATES : qk.I_RATES + 3]
# Residual scaling: accelerations ~ g, angular accelerations ~ g / arm.
_RESIDUAL_SCALE = np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0])


@dataclass(frozen=True)
class QuadrotorTrim:
    """A trimmed hover.

    state (STATE_SIZE,): full state ready to integrate (rotor speeds at the steady state of
    cmd); cmd (4,): the normalised motor commands that hold it. roll_rad, pitch_rad, yaw_rad:
    Z-Y-X Euler angles of the FRD body in NED [rad]. rotor_speeds_rad_s (4,), rotor_thrusts_n
    (4,) and their sum thrust_n [N]. residual: largest |state derivative| entry left (position
    rate excluded) [SI].
    """

    state: np.ndarray
    cmd: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rotor_speeds_rad_s: np.ndarray
    rotor_thrusts_n: np.ndarray
    thrust_n: float
    residual: float


def _build(x: np.ndarray, yaw_rad: float, params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    state = np.zeros(qk.STATE_SIZE)
    state[qk.I_QUAT : qk.I_QUAT + 4] = euler_to_quat(x[0], x[1], yaw_rad)
    speeds = x[2:]
    state[qk.I_ROTOR_SPEED : qk.I_ROTOR_SPEED + ROTOR_COUNT] = speeds
    cmd = np.array([rotor_speed_command(w, params) for w in speeds])
    return state, cmd


def hover_trim(
    params: QuadrotorParams,
    load_force_ned: np.ndarray | None = None,
    wind_ned: np.ndarray | None = None,
    yaw_ned_rad: float = 0.0,
    tolerance: float = 1e-9,
) -> QuadrotorTrim:
    """Hover over ground at heading yaw_ned_rad [rad, from north, clockwise], with the cable
    force load_force_ned (3,) on the joint [N, NED] and the wind wind_ned (3,) [m/s, NED] (both
    default zero). Raises RuntimeError if no trim with motor commands in [0, 1] exists."""
    if not params.rotors_enabled:
        raise ValueError("rotors_enabled must be True to trim (without thrust nothing holds)")
    load = np.zeros(3) if load_force_ned is None else np.asarray(load_force_ned, dtype=float).reshape(3)
    wind = np.zeros(3) if wind_ned is None else np.asarray(wind_ned, dtype=float).reshape(3)
    if not (np.all(np.isfinite(load)) and np.all(np.isfinite(wind)) and math.isfinite(yaw_ned_rad)):
        raise ValueError("load_force_ned, wind_ned and yaw_ned_rad must be finite [N, m/s, rad]")
    kp = params.kernel()

    def residual(x: np.ndarray) -> np.ndarray:
        state, cmd = _build(x, yaw_ned_rad, params)
        return qk.derivative(state, cmd, wind, load, kp)[_RESIDUAL_ROWS] / _RESIDUAL_SCALE

    # Start from the thrust that balances weight and load, the body z axis against it.
    need = -(params.mass_kg * params.gravity_m_s2 * np.array([0.0, 0.0, 1.0]) + load)
    c, s = math.cos(yaw_ned_rad), math.sin(yaw_ned_rad)
    heading = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ need  # NED -> heading axes
    pitch0 = math.atan2(-heading[0], -heading[2])
    roll0 = math.atan2(heading[1], math.hypot(heading[0], heading[2]))
    speed0 = hover_rotor_speed_rad_s(float(np.linalg.norm(need)) / ROTOR_COUNT, params)
    x0 = np.array([roll0, pitch0, speed0, speed0, speed0, speed0])
    solution = root(residual, x0, method="hybr", options={"xtol": 1e-13})
    state, cmd = _build(solution.x, yaw_ned_rad, params)
    worst = float(np.max(np.abs(residual(solution.x) * _RESIDUAL_SCALE)))
    if not worst <= tolerance:
        raise RuntimeError(f"trim did not converge (largest derivative {worst:.3g})")
    # Checked before the rotor-speed derivatives: a speed beyond the command range cannot hold.
    if np.any(cmd < 0.0) or np.any(cmd > 1.0):
        raise RuntimeError(f"trim needs motor commands beyond [0, 1]: {cmd}")
    d = qk.derivative(state, cmd, wind, load, kp)
    worst = float(np.max(np.abs(d[qk.I_VEL :])))
    out = qk.outputs(state, cmd, wind, load, kp)
    thrusts = out[qk.O_ROTOR_THRUST_N : qk.O_ROTOR_THRUST_N + ROTOR_COUNT].copy()
    return QuadrotorTrim(
        state=state,
        cmd=cmd,
        roll_rad=float(solution.x[0]),
        pitch_rad=float(solution.x[1]),
        yaw_rad=float(yaw_ned_rad),
        rotor_speeds_rad_s=solution.x[2:].copy(),
        rotor_thrusts_n=thrusts,
        thrust_n=float(thrusts.sum()),
        residual=worst,
    )
