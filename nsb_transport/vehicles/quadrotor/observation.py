"""What the quadrotor's adaptation stage reads, from its kernel state (NED/FRD) in the ENU world
frame and FLU body axes (``vehicles.adaptation.VehicleState``)."""

from __future__ import annotations

import numpy as np

from nsb_transport.frames import euler_flu_enu, ned_to_enu, quat_to_euler, quat_to_rotmat, yaw_ned_to_enu
from nsb_transport.vehicles.adaptation import VehicleState
from nsb_transport.vehicles.quadrotor import dynamics_kernel as qk


def vehicle_state(state: np.ndarray) -> VehicleState:
    """``VehicleState`` of one quadrotor kernel state (STATE_SIZE,); rotor_speed_rad_s is the
    mean of the four rotor speeds."""
    q = state[qk.I_QUAT : qk.I_QUAT + 4]
    euler_ned = quat_to_euler(q)
    roll, pitch, yaw = euler_flu_enu(euler_ned, yaw_ned_to_enu(euler_ned[2])).tolist()
    p, q_rate, r = state[qk.I_RATES : qk.I_RATES + 3]
    position = ned_to_enu(state[qk.I_POS : qk.I_POS + 3])
    velocity = ned_to_enu(quat_to_rotmat(q) @ state[qk.I_VEL : qk.I_VEL + 3])
    return VehicleState(
        position_m=(float(position[0]), float(position[1]), float(position[2])),
        velocity_m_s=(float(velocity[0]), float(velocity[1]), float(velocity[2])),
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=yaw,
        body_rates_rad_s=(float(p), float(-q_rate), float(-r)),  # FRD -> FLU
        rotor_speed_rad_s=float(np.mean(state[qk.I_ROTOR_SPEED : qk.I_ROTOR_SPEED + 4])),
    )
