"""The X500 quadrotor as a vehicle kind (``vehicles.kind.VehicleKind``)."""

from __future__ import annotations

import numpy as np

from nsb_transport import frames
from nsb_transport.vehicles.adaptation import VehicleState
from nsb_transport.vehicles.kind import VehicleKind
from nsb_transport.vehicles.quadrotor import dynamics_kernel as qk
from nsb_transport.vehicles.quadrotor import messages
from nsb_transport.vehicles.quadrotor.adaptation import QuadrotorAdaptation, QuadrotorAdaptationParams
from nsb_transport.vehicles.quadrotor.observation import vehicle_state
from nsb_transport.vehicles.quadrotor.params import QuadrotorKernel, QuadrotorParams
from nsb_transport.vehicles.quadrotor.trim import hover_trim

THRUST_USABLE_FRACTION = 1.0 / 1.3
"""Share of the full static thrust (four rotors at max speed) a quadrotor may need to hover with
its load [-]: a thrust margin of 1.3 (quadrotor-x500.md), left for the tilt of a turn or of wind
rejection (1 / cos 35 deg = 1.22 at the adaptation stage's tilt limit) and for climbs."""


class Quadrotor(VehicleKind):
    """The Holybro X500 with its cascade adaptation stage."""

    name = "quadrotor"
    loop_kernel = "nsb_transport.vehicles.quadrotor.loop_kernel"
    command_names = messages.COMMAND_NAMES
    state_size = qk.STATE_SIZE
    command_size = qk.CMD_SIZE
    params_type = QuadrotorParams
    adaptation_params_type = QuadrotorAdaptationParams
    params_section = "quadrotor"
    adaptation_section = "quadrotor_adaptation"
    fixed_params = {
        "rotors_enabled": "cannot be set: every run starts from a hover trim, which needs the rotors' thrust"
    }

    def kernel_params(self, params: QuadrotorParams) -> QuadrotorKernel:
        return params.kernel()

    def joint_offset_m(self, params: QuadrotorParams) -> float:
        return params.joint_offset_m

    def hover(
        self,
        params: QuadrotorParams,
        position_enu: np.ndarray,
        yaw_enu_rad: float,
        load_force_enu: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        trim = hover_trim(
            params,
            load_force_ned=frames.enu_to_ned(load_force_enu),
            yaw_ned_rad=frames.yaw_enu_to_ned(yaw_enu_rad),
        )
        state = np.array(trim.state, dtype=float)
        state[qk.I_POS : qk.I_POS + 3] = frames.enu_to_ned(position_enu)
        return state, np.array(trim.cmd, dtype=float)

    def adapter(
        self,
        adaptation: QuadrotorAdaptationParams,
        params: QuadrotorParams,
        yaw_enu_rad: float,
        load_force_enu: np.ndarray,
    ) -> QuadrotorAdaptation:
        trim = hover_trim(
            params,
            load_force_ned=frames.enu_to_ned(np.asarray(load_force_enu, dtype=float)),
            yaw_ned_rad=frames.yaw_enu_to_ned(float(yaw_enu_rad)),
        )
        return QuadrotorAdaptation(adaptation, trim=trim, vehicle=params)

    def thrust_need_and_usable_n(self, params: QuadrotorParams, load_n: float) -> tuple[float, float]:
        return load_n + params.mass_kg * params.gravity_m_s2, THRUST_USABLE_FRACTION * params.max_thrust_n

    def flapping_rad(self, states: np.ndarray) -> np.ndarray:
        return messages.flapping_rad(states)

    def vehicle_state(self, state: np.ndarray) -> VehicleState:
        return vehicle_state(state)


KIND = Quadrotor()
