"""How the X-Cell maps onto the messages (``msg_defs/nsb_transport_msgs``).

VehicleState: the observation (``loop_kernel.observe``: position, velocity, attitude, FLU body
rates, Euler angles), ``rotor_speed_rad_s`` the main rotor's Omega, ``flap_a1_rad`` and
``flap_b1_rad`` the tip-path-plane flapping (``flapping_rad``). ActuatorCommand: the five
commands as the model takes them (``COMMAND_NAMES``: collective, longitudinal and lateral cyclic,
tail pitch [rad], the governor's rotor-speed set-point [rad/s]).
"""

from __future__ import annotations

import numpy as np

from nsb_transport.vehicles.xcell60.dynamics_kernel import I_A1, I_B1

COMMAND_NAMES = (
    "collective_rad",
    "lon_cyclic_rad",
    "lat_cyclic_rad",
    "tail_pitch_rad",
    "rotor_speed_ref_rad_s",
)


def flapping_rad(states: np.ndarray) -> np.ndarray:
    """(m, 2) flapping a1, b1 [rad] of the X-Cell kernel states (m, >= STATE_SIZE)."""
    return states[:, (I_A1, I_B1)]
