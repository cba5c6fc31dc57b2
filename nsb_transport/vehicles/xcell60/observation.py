"""What the X-Cell's adaptation stage reads, from its kernel state (NED/FRD) in the ENU world
frame and FLU body axes (``vehicles.adaptation.VehicleState``)."""

from __future__ import annotations

import numpy as np

from nsb_transport.frames import euler_flu_enu
from nsb_transport.vehicles.adaptation import VehicleState
from nsb_transport.vehicles.rigid_body_kernel import (
    OBS_EULER_NED,
    OBS_POS,
    OBS_RATES_FLU,
    OBS_ROTOR,
    OBS_SIZE,
    OBS_VEL,
    OBS_YAW_ENU,
)
from nsb_transport.vehicles.xcell60.loop_kernel import observe_one


def vehicle_state(state: np.ndarray) -> VehicleState:
    """``VehicleState`` of one X-Cell kernel state (STATE_SIZE,): the kernel's observation
    (``loop_kernel.observe_one``), the numbers the fused loop's adaptation stage reads."""
    obs = np.zeros(OBS_SIZE)
    observe_one(np.ascontiguousarray(state, dtype=float), obs)
    roll, pitch, yaw = euler_flu_enu(obs[OBS_EULER_NED : OBS_EULER_NED + 3], obs[OBS_YAW_ENU]).tolist()
    return VehicleState(
        position_m=tuple(obs[OBS_POS : OBS_POS + 3].tolist()),
        velocity_m_s=tuple(obs[OBS_VEL : OBS_VEL + 3].tolist()),
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=yaw,
        body_rates_rad_s=tuple(obs[OBS_RATES_FLU : OBS_RATES_FLU + 3].tolist()),
        rotor_speed_rad_s=float(obs[OBS_ROTOR]),
    )
