"""How the quadrotor maps onto the messages (``msg_defs/nsb_transport_msgs``), until they carry
any vehicle (issue 10, item 5).

HelicopterState: the observation (``loop_kernel.observe``), ``rotor_speed_rad_s`` the mean of
the four rotor speeds, no flapping (``flapping_rad``: zeros). ServoCommand: the four normalised
motor commands u_0..u_3 in the first four fields (collective, longitudinal, lateral, tail), 0.0
in ``throttle_or_rotor_speed``: the testbed's command rows are as long as the fleet's longest
kind's, and a quadrotor's row is zero past its four (``servo_command`` pads to five).
"""

from __future__ import annotations

import numpy as np

from nsb_transport.vehicles.quadrotor.dynamics_kernel import CMD_SIZE


def servo_command(commands: np.ndarray) -> np.ndarray:
    """(m, 5) ServoCommand fields: u_0..u_3, then 0.0."""
    out = np.zeros((commands.shape[0], 5))
    out[:, :CMD_SIZE] = commands[:, :CMD_SIZE]
    return out


def flapping_rad(states: np.ndarray) -> np.ndarray:
    """(m, 2) zeros: a quadrotor's rotors do not flap in this model."""
    return np.zeros((states.shape[0], 2))
