"""Trim of the X-Cell .60 model: attitude and commands that make the state derivative zero.

Unknowns: roll, pitch, a1, b1, collective, longitudinal cyclic, lateral cyclic, tail-pitch command
and the throttle (governor on: set through the governor integral, omega_i = delta_t / K_i;
governor off: the throttle command). Equations: the three translational and three rotational
accelerations, a1_dot, b1_dot and Omega_dot; with the governor on, Omega = Omega_c makes the
integral stationary, and the servo states are put at their steady state, so every derivative
except the position rate vanishes. Frames as in the kernel: NED, FRD, quaternion body -> NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares, root

from nsb_transport.frames import euler_to_quat, quat_to_rotmat
from nsb_transport.vehicles.xcell60 import dynamics_kernel as xk
from nsb_transport.vehicles.xcell60.params import XCellKernel, XCellParams

# Residual rows: accelerations (6), flapping rates (2), rotor acceleration (1).
_RESIDUAL_ROWS = np.array(
    [
        xk.I_VEL,
        xk.I_VEL + 1,
        xk.I_VEL + 2,
        xk.I_RATES,
        xk.I_RATES + 1,
        xk.I_RATES + 2,
        xk.I_A1,
        xk.I_B1,
        xk.I_OMEGA,
    ]
)


@dataclass(frozen=True)
class Trim:
    """A trimmed flight condition.

    state (STATE_SIZE,): full state ready to integrate (servo states at steady state, governor
    integral at delta_t / K_i); cmd (5,): the commands that hold it (5th: Omega_c [rad/s] with
    the governor, else the throttle). Angles [rad], forces [N], torques [N m], powers [W].
    residual: largest |state derivative| entry left (position rate excluded) [SI].
    """

    state: np.ndarray
    cmd: np.ndarray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    a1_rad: float
    b1_rad: float
    collective_rad: float
    lon_cyclic_rad: float
    lat_cyclic_rad: float
    tail_pitch_cmd_rad: float
    throttle: float
    rotor_speed_rad_s: float
    thrust_n: float
    rotor_torque_n_m: float
    rotor_power_w: float
    induced_velocity_m_s: float
    tail_rotor_force_n: float
    engine_power_w: float
    residual: float


def _build(
    x: np.ndarray, kp: XCellKernel, velocity_ned: np.ndarray, yaw_rad: float, governor: bool, omega: float
) -> tuple[np.ndarray, np.ndarray]:
    roll, pitch, a1, b1, col, lon, lat, tail, throttle = x
    state = np.zeros(xk.STATE_SIZE)
    q = euler_to_quat(roll, pitch, yaw_rad)
    state[xk.I_QUAT : xk.I_QUAT + 4] = q
    state[xk.I_VEL : xk.I_VEL + 3] = quat_to_rotmat(q).T @ velocity_ned
    state[xk.I_A1] = a1
    state[xk.I_B1] = b1
    state[xk.I_OMEGA] = omega
    if governor:
        cmd = np.array([col, lon, lat, tail, omega])
        state[xk.I_GOV] = throttle / kp.governor_ki_per_rad
    else:
        cmd = np.array([col, lon, lat, tail, throttle])
    xk.servo_steady_state(state, cmd, kp)
    return state, cmd


def _solve(
    params: XCellParams,
    velocity_ned: np.ndarray,
    load_force_ned: np.ndarray,
    wind_ned: np.ndarray,
    yaw_rad: float,
    rotor_speed_rad_s: float | None,
    tolerance: float,
) -> Trim:
    if not params.aero_enabled:
        raise ValueError("aero_enabled must be True to trim (without aerodynamics nothing holds)")
    kp = params.kernel()
    load = np.asarray(load_force_ned, dtype=float).reshape(3)
    wind = np.asarray(wind_ned, dtype=float).reshape(3)
    velocity = np.asarray(velocity_ned, dtype=float).reshape(3)
    if not (np.all(np.isfinite(load)) and np.all(np.isfinite(wind)) and np.all(np.isfinite(velocity))):
        raise ValueError("load_force_ned, wind_ned and the flight velocity must be finite [N, m/s]")
    omega = params.nominal_rotor_speed_rad_s if rotor_speed_rad_s is None else float(rotor_speed_rad_s)
    if not (math.isfinite(omega) and omega > 0.0):
        raise ValueError(f"rotor_speed_rad_s must be a finite number > 0 [rad/s], got {omega!r}")
    governor = params.governor_enabled

    # Residual scaling: accelerations ~ g, angular accelerations ~ g / arm, rates ~ 1/tau_e.
    scale = np.array([1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 1.0, 1.0, 10.0])

    def residual(x: np.ndarray) -> np.ndarray:
        state, cmd = _build(x, kp, velocity, yaw_rad, governor, omega)
        d = xk.derivative(state, cmd, wind, load, kp)
        return d[_RESIDUAL_ROWS] / scale

    weight = kp.mass_kg * kp.gravity_m_s2 + max(load[2], 0.0)
    col0 = 0.1 * math.sqrt(max(weight, 1.0) / (kp.mass_kg * 9.81))
    x0 = np.array([0.08, 0.0, 0.0, 0.008, col0, 0.0, 0.0, 0.075, 0.56])
    solution = root(residual, x0, method="hybr", options={"xtol": 1e-13})
    x = solution.x
    if np.max(np.abs(residual(x))) > tolerance:
        fit = least_squares(residual, x, xtol=1e-15, ftol=1e-15, gtol=1e-15, method="lm")
        x = fit.x
    state, cmd = _build(x, kp, velocity, yaw_rad, governor, omega)
    d = xk.derivative(state, cmd, wind, load, kp)
    worst = float(np.max(np.abs(np.delete(d, [xk.I_POS, xk.I_POS + 1, xk.I_POS + 2]))))
    if not worst <= tolerance:
        raise RuntimeError(
            f"trim did not converge (largest derivative {worst:.3g}); the condition may need "
            "commands beyond the input ranges"
        )
    sat = xk.saturate_command(cmd, kp)
    if np.any(np.abs(sat - cmd) > 1e-12) or not 0.0 < x[8] < 1.0:
        raise RuntimeError(f"trim needs commands beyond the input ranges: cmd {cmd}, throttle {x[8]}")
    out = xk.outputs(state, cmd, wind, load, kp)
    return Trim(
        state=state,
        cmd=cmd,
        roll_rad=float(x[0]),
        pitch_rad=float(x[1]),
        yaw_rad=float(yaw_rad),
        a1_rad=float(x[2]),
        b1_rad=float(x[3]),
        collective_rad=float(x[4]),
        lon_cyclic_rad=float(x[5]),
        lat_cyclic_rad=float(x[6]),
        tail_pitch_cmd_rad=float(x[7]),
        throttle=float(x[8]),
        rotor_speed_rad_s=omega,
        thrust_n=float(out[xk.O_THRUST_N]),
        rotor_torque_n_m=float(out[xk.O_ROTOR_TORQUE_N_M]),
        rotor_power_w=float(out[xk.O_ROTOR_POWER_W]),
        induced_velocity_m_s=float(out[xk.O_INDUCED_VELOCITY_M_S]),
        tail_rotor_force_n=float(out[xk.O_TAIL_FORCE_N]),
        engine_power_w=float(out[xk.O_ENGINE_POWER_W]),
        residual=worst,
    )


def hover_trim(
    params: XCellParams,
    load_force_ned: np.ndarray | None = None,
    wind_ned: np.ndarray | None = None,
    yaw_ned_rad: float = 0.0,
    rotor_speed_rad_s: float | None = None,
    tolerance: float = 1e-9,
) -> Trim:
    """Hover over ground (zero ground velocity) at heading yaw_ned_rad [rad, from north,
    clockwise], with the cable force load_force_ned (3,) on the joint [N, NED] and the wind
    wind_ned (3,) [m/s, NED] (both default zero). rotor_speed_rad_s: trimmed rotor speed and
    governor set-point [rad/s] (default the nominal 167). Raises RuntimeError if no trim within
    the input ranges is found."""
    zeros = np.zeros(3)
    return _solve(
        params,
        zeros,
        zeros if load_force_ned is None else load_force_ned,
        zeros if wind_ned is None else wind_ned,
        yaw_ned_rad,
        rotor_speed_rad_s,
        tolerance,
    )


def forward_trim(
    params: XCellParams,
    speed_m_s: float,
    load_force_ned: np.ndarray | None = None,
    wind_ned: np.ndarray | None = None,
    yaw_ned_rad: float = 0.0,
    rotor_speed_rad_s: float | None = None,
    tolerance: float = 1e-9,
) -> Trim:
    """Level straight flight at speed_m_s [m/s] over ground along the heading yaw_ned_rad [rad],
    otherwise as ``hover_trim``."""
    if not math.isfinite(speed_m_s):
        raise ValueError(f"speed_m_s must be finite [m/s], got {speed_m_s!r}")
    zeros = np.zeros(3)
    velocity = speed_m_s * np.array([math.cos(yaw_ned_rad), math.sin(yaw_ned_rad), 0.0])
    return _solve(
        params,
        velocity,
        zeros if load_force_ned is None else load_force_ned,
        zeros if wind_ned is None else wind_ned,
        yaw_ned_rad,
        rotor_speed_rad_s,
        tolerance,
    )
