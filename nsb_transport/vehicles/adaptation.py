"""Vehicle-independent side of the adaptation stage (paper Section VI-C, Fig. 4).

The kinematic controller hands every vehicle a velocity command v_c,i = [x', y', z', psi']
(ENU world velocity [m/s] and heading rate [rad/s]); an adapter turns it into that vehicle's
actuator commands. ``VehicleAdapter`` is the interface any vehicle kind's stage implements
(``vehicles/xcell60/adaptation.py``, ``vehicles/quadrotor/adaptation.py``) so the controller
never changes; ``VehicleState`` is what an adapter may read, in the ENU world frame and FLU body
axes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Measured state of one vehicle, ENU world frame, FLU body axes, plain floats.

    position_m (3,): c.g. position [m, ENU].
    velocity_m_s (3,): c.g. velocity [m/s, ENU].
    roll_rad, pitch_rad, yaw_rad: Z-Y-X Euler angles of the FLU body in ENU [rad]. roll > 0
        lowers the right side; pitch > 0 lowers the nose (rotation about the left-pointing y
        axis, so the opposite sign of the NED/FRD pitch); yaw from +x (east), counter-clockwise.
    body_rates_rad_s (3,): p, q, r about the FLU body axes [rad/s] (q > 0 nose going down,
        r > 0 turning left).
    rotor_speed_rad_s: rotor speed [rad/s]: the X-Cell's main rotor, a multirotor's mean.
    """

    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    body_rates_rad_s: tuple[float, float, float]
    rotor_speed_rad_s: float = 0.0

    def heading_rate_rad_s(self) -> float:
        """Yaw-angle rate psi' [rad/s] from the body rates (Z-Y-X Euler kinematics); far from
        pitch +-90 deg."""
        _, q, r = self.body_rates_rad_s
        return (q * math.sin(self.roll_rad) + r * math.cos(self.roll_rad)) / math.cos(self.pitch_rad)


def heading_frame(vx_m_s: float, vy_m_s: float, yaw_rad: float) -> tuple[float, float]:
    """World (ENU) horizontal velocity [m/s] -> (forward, left) components [m/s] in the frame
    turned by the heading yaw_rad [rad] about the vertical, roll and pitch ignored (VI-C)."""
    c = math.cos(yaw_rad)
    s = math.sin(yaw_rad)
    return c * vx_m_s + s * vy_m_s, -s * vx_m_s + c * vy_m_s


@runtime_checkable
class VehicleAdapter(Protocol):
    """Adaptation stage of one vehicle: velocity command -> actuator commands.

    command_size: length of the array ``update`` returns.
    reset(state): forget the loop memory (integrators, filters) and start from ``state``.
    update(v_c, state, dt_s): v_c (4,) = [x', y', z'] [m/s, ENU] and psi' [rad/s]
        (counter-clockwise); state: the vehicle's measured ``VehicleState``; dt_s: time since
        the previous call [s]. Returns the saturated actuator commands (command_size,).
    """

    command_size: int

    def reset(self, state: VehicleState) -> None: ...

    def update(self, v_c: np.ndarray, state: VehicleState, dt_s: float) -> np.ndarray: ...
