"""The X-Cell .60 helicopter as a vehicle kind (``vehicles.kind.VehicleKind``)."""

from __future__ import annotations

import numpy as np

from nsb_transport import frames
from nsb_transport.vehicles.adaptation import VehicleState
from nsb_transport.vehicles.kind import VehicleKind
from nsb_transport.vehicles.xcell60 import dynamics_kernel as xk
from nsb_transport.vehicles.xcell60 import messages
from nsb_transport.vehicles.xcell60.adaptation import XCellAdaptation, XCellAdaptationParams
from nsb_transport.vehicles.xcell60.observation import vehicle_state
from nsb_transport.vehicles.xcell60.params import XCellKernel, XCellParams
from nsb_transport.vehicles.xcell60.trim import hover_trim

THRUST_USABLE_FRACTION = 0.65
"""Share of the main rotor's thrust limit T_max a vehicle may need to hover with its load [-].
T_max = C_T,max rho (Omega_nom R)^2 pi R^2 ([H] Eq. 15.7; xcell60-model.md 1.2: 2.5 m g; 200 N
with Table 15.1 at the paper's air, ``main_rotor_thrust_max_n``). The model runs out earlier: in
hover the collective (0.183 rad) saturates and the engine (2000 W) reaches full throttle at
~165-170 N, 0.82-0.85 T_max (computed with ``trim.hover_trim`` under a vertical load). 0.65
(130 N: 50 N of load on an 8.2 kg X-Cell) keeps ~20 % of T_max and ~20 % of collective for
climbs, turns, gusts and load-share transients."""


def main_rotor_thrust_max_n(heli: XCellParams) -> float:
    """T_max = C_T,max rho (Omega_nom R)^2 pi R^2 [N] ([H] Eq. 15.7: the kernel's C_T clip at the
    nominal rotor speed; 200 N, 2.5 m g, with Table 15.1 at the paper's air)."""
    tip_speed_m_s = heli.nominal_rotor_speed_rad_s * heli.main_rotor_radius_m
    disc_area_m2 = np.pi * heli.main_rotor_radius_m**2
    return heli.main_rotor_ct_max * heli.air_density_kg_m3 * tip_speed_m_s**2 * disc_area_m2


class XCell60(VehicleKind):
    """The Gavrilets X-Cell .60 with its governor and PID adaptation stage."""

    name = "xcell60"
    loop_kernel = "nsb_transport.vehicles.xcell60.loop_kernel"
    command_names = messages.COMMAND_NAMES
    state_size = xk.STATE_SIZE
    command_size = xk.CMD_SIZE
    params_type = XCellParams
    adaptation_params_type = XCellAdaptationParams
    params_section = "helicopter"
    adaptation_section = "adaptation"
    fixed_params = {
        "aero_enabled": "cannot be set: every run starts from a hover trim, which needs the aerodynamics"
    }

    def kernel_params(self, params: XCellParams) -> XCellKernel:
        return params.kernel()

    def joint_offset_m(self, params: XCellParams) -> float:
        return params.joint_offset_m

    def hover(
        self, params: XCellParams, position_enu: np.ndarray, yaw_enu_rad: float, load_force_enu: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        trim = hover_trim(
            params,
            load_force_ned=frames.enu_to_ned(load_force_enu),
            yaw_ned_rad=frames.yaw_enu_to_ned(yaw_enu_rad),
        )
        state = np.array(trim.state, dtype=float)
        state[xk.I_POS : xk.I_POS + 3] = frames.enu_to_ned(position_enu)
        return state, np.array(trim.cmd, dtype=float)

    def adapter(
        self,
        adaptation: XCellAdaptationParams,
        params: XCellParams,
        yaw_enu_rad: float,
        load_force_enu: np.ndarray,
    ) -> XCellAdaptation:
        trim = hover_trim(
            params,
            load_force_ned=frames.enu_to_ned(np.asarray(load_force_enu, dtype=float)),
            yaw_ned_rad=frames.yaw_enu_to_ned(float(yaw_enu_rad)),
        )
        return XCellAdaptation(adaptation, trim=trim, heli=params)

    def thrust_need_and_usable_n(self, params: XCellParams, load_n: float) -> tuple[float, float]:
        return (
            load_n + params.mass_kg * params.gravity_m_s2,
            THRUST_USABLE_FRACTION * main_rotor_thrust_max_n(params),
        )

    def flapping_rad(self, states: np.ndarray) -> np.ndarray:
        return messages.flapping_rad(states)

    def vehicle_state(self, state: np.ndarray) -> VehicleState:
        return vehicle_state(state)


KIND = XCell60()
