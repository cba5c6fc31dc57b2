"""How the quadrotor maps onto the messages (``msg_defs/nsb_transport_msgs``).

VehicleState: the observation (``loop_kernel.observe``), ``rotor_speed_rad_s`` the mean of the
four rotor speeds, no flapping (``flapping_rad``: zeros). ActuatorCommand: the four normalised
motor commands u_0..u_3 [-] (``COMMAND_NAMES``), motors in the order of
``params.rotor_positions_frd_m``.
"""

from __future__ import annotations

import numpy as np

from nsb_transport.vehicles.quadrotor.dynamics_kernel import CMD_SIZE

COMMAND_NAMES = tuple(f"motor_{k}" for k in range(CMD_SIZE))  # ActuatorCommand.command, [-] in 0..1


def flapping_rad(states: np.ndarray) -> np.ndarray:
    """(m, 2) zeros: a quadrotor's rotors do not flap in this model."""
    return np.zeros((states.shape[0], 2))
