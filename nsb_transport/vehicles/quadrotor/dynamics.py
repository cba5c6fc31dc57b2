"""Plain numpy form of the quadrotor derivative (``dynamics_kernel.derivative``), written with
vectors and matrices from ``QuadrotorParams`` rather than the kernel's scalar expressions, so a
test comparing the two checks the kernel against a second derivation. Same frames, state layout
and inputs as the kernel; not for the hot loop.
"""

from __future__ import annotations

import numpy as np

from nsb_transport.frames import quat_to_rotmat
from nsb_transport.vehicles.quadrotor import dynamics_kernel as qk
from nsb_transport.vehicles.quadrotor.params import ROTOR_TURNING_DIRECTION, QuadrotorParams

_DOWN = np.array([0.0, 0.0, 1.0])


def derivative(
    state: np.ndarray,
    cmd: np.ndarray,
    wind_ned: np.ndarray,
    load_force_ned: np.ndarray,
    params: QuadrotorParams,
) -> np.ndarray:
    """State derivative (STATE_SIZE,): Newton-Euler for the composite body about its c.g., four
    Gazebo MulticopterMotorModel rotors, frame drag and the cable force at the joint."""
    q = state[qk.I_QUAT : qk.I_QUAT + 4]
    R = quat_to_rotmat(q / np.linalg.norm(q))
    v = state[qk.I_VEL : qk.I_VEL + 3]
    omega = state[qk.I_RATES : qk.I_RATES + 3]
    speeds = state[qk.I_ROTOR_SPEED : qk.I_ROTOR_SPEED + 4]
    inertia = np.diag(params.inertia_kg_m2)
    air = v - R.T @ wind_ned
    load = R.T @ load_force_ned
    joint = params.joint_offset_m * _DOWN

    u = np.clip(cmd, 0.0, 1.0)
    idle, top = params.idle_rotor_speed_rad_s, params.max_rotor_speed_rad_s
    demand = idle + u * (top - idle)
    force = load.copy()
    moment = np.cross(joint, load)
    d_speed = np.zeros(4)
    tau_up, tau_down = params.motor_time_constant_up_s, params.motor_time_constant_down_s
    for i, r in enumerate(params.rotor_positions_frd_m):
        static = params.motor_constant_n_s2 * speeds[i] ** 2
        hub_air = air + np.cross(omega, r)
        axial = hub_air @ _DOWN
        in_plane = hub_air - axial * _DOWN
        f = np.zeros(3)
        if params.rotors_enabled:
            tau = tau_up if demand[i] > speeds[i] else tau_down
            d_speed[i] = (demand[i] - speeds[i]) / tau
            loss = 1.0
            if params.aero_enabled:
                loss = float(np.clip(1.0 - abs(axial) / params.axial_thrust_loss_speed_m_s, 0.0, 1.0))
            f -= static * loss * _DOWN
            moment += ROTOR_TURNING_DIRECTION[i] * params.moment_constant_m * static * _DOWN
        if params.aero_enabled:
            f -= abs(speeds[i]) * params.rotor_drag_coefficient_n_s2_m * in_plane
            moment -= abs(speeds[i]) * params.rolling_moment_coefficient_n_s2 * in_plane
        force += f
        moment += np.cross(r, f)
    if params.aero_enabled:
        areas = params.body_drag_coefficient * np.array(
            [params.body_area_x_m2, params.body_area_y_m2, params.body_area_z_m2]
        )
        force -= 0.5 * params.air_density_kg_m3 * np.linalg.norm(air) * areas * air

    m = params.mass_kg
    dx = np.empty(qk.STATE_SIZE)
    dx[qk.I_POS : qk.I_POS + 3] = R @ v
    dx[qk.I_VEL : qk.I_VEL + 3] = -np.cross(omega, v) + params.gravity_m_s2 * (R.T @ _DOWN) + force / m
    w, x, y, z = q
    omega_matrix = np.array([[-x, -y, -z], [w, -z, y], [z, w, -x], [-y, x, w]])
    dx[qk.I_QUAT : qk.I_QUAT + 4] = 0.5 * omega_matrix @ omega
    dx[qk.I_RATES : qk.I_RATES + 3] = np.linalg.solve(inertia, moment - np.cross(omega, inertia @ omega))
    dx[qk.I_ROTOR_SPEED : qk.I_ROTOR_SPEED + 4] = d_speed
    return dx
