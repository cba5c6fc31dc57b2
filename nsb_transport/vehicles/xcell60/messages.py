"""How the X-Cell maps onto the messages (``msg_defs/nsb_transport_msgs``).

HelicopterState: the observation (``loop_kernel.observe``: position, velocity, attitude, FLU
body rates, Euler angles), ``rotor_speed_rad_s`` the main rotor's Omega, ``flap_a1_rad`` and
``flap_b1_rad`` the tip-path-plane flapping (``flapping_rad``). ServoCommand: the five commands
as they are (collective, longitudinal and lateral cyclic, tail pitch [rad], rotor-speed
set-point [rad/s], MODE_ROTOR_SPEED: the adaptation stage runs the governor).
"""

from __future__ import annotations

import numpy as np

from nsb_transport.vehicles.xcell60.dynamics_kernel import CMD_SIZE, I_A1, I_B1


def servo_command(commands: np.ndarray) -> np.ndarray:
    """(m, 5) ServoCommand fields: the five commands as they are."""
    return commands[:, :CMD_SIZE].copy()


def flapping_rad(states: np.ndarray) -> np.ndarray:
    """(m, 2) flapping a1, b1 [rad] of the X-Cell kernel states (m, >= STATE_SIZE)."""
    return states[:, (I_A1, I_B1)]
