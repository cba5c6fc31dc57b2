"""Parameters of the MIT X-Cell .60 SE nonlinear helicopter model (Gavrilets, [H]).

Values from Table 15.1 of [H] and the constants of its text; print errors "[H] 4.x" and
sections "ref x.y" below refer to the summary ``/work/shared/reference/xcell60-model.md``.
Air density and gravity default to the seed paper's Table I (San Juan): 1.151 kg/m^3 and
9.7917 m/s^2. The model is written in NED navigation axes and FRD body axes.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

from nsb_transport.validation import require_non_negative, require_positive


def _fraction(value: float, name: str, low_open: bool) -> None:
    ok = math.isfinite(value) and value <= 1.0 and (value > 0.0 if low_open else value >= 0.0)
    if not ok:
        interval = "(0, 1]" if low_open else "[0, 1]"
        raise ValueError(f"{name} must lie in {interval}, got {value!r}")


class XCellKernel(NamedTuple):
    """Float-only view of ``XCellParams`` for the numba kernel (same names, same units), plus
    derived constants (``sigma_*``, ``disc_area_*``, ``tail_blockage``, ``wake_ratio_*``...)."""

    mass_kg: float
    inertia_xx_kg_m2: float
    inertia_yy_kg_m2: float
    inertia_zz_kg_m2: float
    hub_stiffness_n_m_rad: float
    flybar_lock_number: float
    lat_cyclic_flap_gain: float
    lon_cyclic_flap_gain: float
    flap_speed_scaling: float
    nominal_rotor_speed_rad_s: float
    main_rotor_radius_m: float
    main_rotor_chord_m: float
    main_rotor_lift_slope_per_rad: float
    main_rotor_profile_drag: float
    main_rotor_ct_max: float
    tail_rotor_radius_m: float
    tail_rotor_chord_m: float
    tail_rotor_lift_slope_per_rad: float
    tail_rotor_profile_drag: float
    tail_rotor_ct_max: float
    tail_gear_ratio: float
    engine_gear_ratio: float
    tail_pitch_trim_rad: float
    fin_area_m2: float
    fin_lift_slope_per_rad: float
    fin_wake_fraction: float
    stab_area_m2: float
    stab_lift_slope_per_rad: float
    engine_idle_power_w: float
    engine_max_power_w: float
    governor_kp_s_rad: float
    governor_ki_per_rad: float
    fus_area_x_m2: float
    fus_area_y_m2: float
    fus_area_z_m2: float
    hub_height_m: float
    tail_rotor_arm_m: float
    tail_rotor_height_m: float
    stab_arm_m: float
    wake_contraction: float
    inflow_newton_damping: float
    inflow_full_newton_below: float
    inflow_tolerance: float
    inflow_max_iterations: float
    wake_intensity_max: float
    rotating_inertia_kg_m2: float
    tail_curve_air_density_kg_m3: float
    servo_zero_rad_s: float
    servo_pole_rad_s: float
    servo_natural_freq_rad_s: float
    servo_damping: float
    tail_servo_natural_freq_rad_s: float
    tail_servo_damping: float
    collective_limit_rad: float
    cyclic_limit_rad: float
    tail_pitch_cmd_limit_rad: float
    rotor_speed_floor_rad_s: float
    air_density_kg_m3: float
    gravity_m_s2: float
    joint_offset_m: float
    governor_enabled: float
    aero_enabled: float
    servo_dynamics_enabled: float
    # derived
    sigma_mr: float
    sigma_tr: float
    disc_area_mr_m2: float
    disc_area_tr_m2: float
    tail_blockage: float
    wake_ratio_start: float
    wake_ratio_full: float
    tail_tip_speed_nominal_m_s: float


@dataclass(frozen=True)
class XCellParams:
    """X-Cell .60 SE model parameters (Table 15.1 of [H] unless noted). SI units.

    Airframe: mass_kg 8.2; inertia_{xx,yy,zz}_kg_m2 0.18, 0.34, 0.28 about the c.g. (cross
    products neglected in [H]).
    Rotor + flybar flapping: hub_stiffness_n_m_rad K_beta 54 (total hub spring); flybar_lock_number
    gamma_fb 0.8; lat/lon_cyclic_flap_gain B/A_delta at nominal rpm 4.2 rad/rad;
    flap_speed_scaling K_mu 0.2.
    Main rotor: nominal_rotor_speed_rad_s 167; radius 0.775 m; chord 0.058 m (2 blades);
    lift slope 5.5 1/rad; profile drag C_D0 0.024; main_rotor_ct_max 0.0055 (Table 15.1;
    [H] 4.8: the text's 2.5 mg gives 0.0052 at the tabulated tip speed, the table value is kept).
    Tail rotor: radius 0.13 m, chord 0.029 m (2 blades), lift slope 5.0 1/rad, C_D0 0.024,
    tail_rotor_ct_max 0.05, tail_gear_ratio n_tr 4.66, engine_gear_ratio n_es 9.0,
    tail_pitch_trim_rad delta_r^trim 0.1 (delta_r = delta_r^cmd + delta_r^trim).
    Fin / stabiliser: fin_area_m2 0.012, fin_lift_slope_per_rad 2.0, fin_wake_fraction
    eps_vf^tr 0.2 (fin area in the tail-rotor wake); stab_area_m2 0.01, stab_lift_slope 3.0.
    Engine / governor: engine_idle_power_w 0 (P_e = P_idle + (P_max - P_idle) delta_t, i.e. the
    source's P_max delta_t for the tabulated idle of 0), engine_max_power_w 2000,
    governor_kp_s_rad 0.01, governor_ki_per_rad 0.02.
    Fuselage drag areas: fus_area_{x,y,z}_m2 0.1, 0.22, 0.15.
    Geometry: hub_height_m h_mr 0.235 (hub above c.g.), tail_rotor_arm_m l_tr 0.91 (behind the
    c.g.), tail_rotor_height_m h_tr 0.08 (above), stab_arm_m l_ht 0.71 (behind). The fin sits at
    the tail rotor (ref 1.5), the stabiliser on the c.g. height.
    Text constants of [H]: wake_contraction eta_w 0.9; inflow_newton_damping f_j 0.6 (Padfield);
    inflow_full_newton_below 1e-3: steps smaller than this are taken undamped (quadratic
    convergence to the same root; not in [H]); inflow_tolerance 1e-10 on the inflow ratio and
    inflow_max_iterations 60 (bounds of the iteration, not in [H]); wake_intensity_max
    K_lambda 1.5 (fully immersed tail surfaces).
    rotating_inertia_kg_m2 I_rot 0.095: the text's "2.5 main-rotor blade inertias" ([H] 4.10).
        With it and the tabulated governor gains, Eq. 15.34 gives omega_n 1.59 rad/s, zeta 0.77;
        the identified 1.3 rad/s, 0.63 would need 0.142. The stated model value is kept.
    tail_curve_air_density_kg_m3 1.225: density at which the digitised tail-rotor derivative
        curves (Figs. 15.8/15.9, ref 1.4) are taken to hold; the curves are scaled by
        rho/this (and by rotor speed) since they are C_T derivatives times rho (Omega R)^n.
    Servos ([H] 15.5, ref 1.3): servo_zero_rad_s T_z 104, servo_pole_rad_s T_p 33 (rad/s, [H]
    4.7), servo_natural_freq_rad_s 36, servo_damping 0.5 for collective and cyclic;
    tail_servo_natural_freq_rad_s 2 pi 7, tail_servo_damping 0.6. No rate limits (none given).
    Input ranges ([H] 15.5, ref 6): collective_limit_rad 0.183, cyclic_limit_rad 0.096,
    tail_pitch_cmd_limit_rad 0.38 (all symmetric); throttle [0, 1].
    rotor_speed_floor_rad_s 1.0: numerical floor for the rotor speed where it divides (engine
    torque P/Omega, tip speed), so a stopped rotor stays finite.
    air_density_kg_m3 1.151, gravity_m_s2 9.7917: seed paper Table I.
    joint_offset_m l_l 0.2: spherical cable joint below the c.g. on the body z axis (paper 17).
    governor_enabled: True: 5th command is the governor rotor-speed set-point Omega_c [rad/s]
        (Eqs. 15.28-15.31); False: it is the throttle delta_t in [0, 1].
    aero_enabled: False switches off every aerodynamic, hub-spring and engine force and moment
        and freezes the rotor states (a1, b1, Omega, governor integral): a bare rigid body.
    servo_dynamics_enabled: False: surfaces follow the saturated commands instantly.
    """

    mass_kg: float = 8.2
    inertia_xx_kg_m2: float = 0.18
    inertia_yy_kg_m2: float = 0.34
    inertia_zz_kg_m2: float = 0.28
    hub_stiffness_n_m_rad: float = 54.0
    flybar_lock_number: float = 0.8
    lat_cyclic_flap_gain: float = 4.2
    lon_cyclic_flap_gain: float = 4.2
    flap_speed_scaling: float = 0.2
    nominal_rotor_speed_rad_s: float = 167.0
    main_rotor_radius_m: float = 0.775
    main_rotor_chord_m: float = 0.058
    main_rotor_lift_slope_per_rad: float = 5.5
    main_rotor_profile_drag: float = 0.024
    main_rotor_ct_max: float = 0.0055
    tail_rotor_radius_m: float = 0.13
    tail_rotor_chord_m: float = 0.029
    tail_rotor_lift_slope_per_rad: float = 5.0
    tail_rotor_profile_drag: float = 0.024
    tail_rotor_ct_max: float = 0.05
    tail_gear_ratio: float = 4.66
    engine_gear_ratio: float = 9.0
    tail_pitch_trim_rad: float = 0.1
    fin_area_m2: float = 0.012
    fin_lift_slope_per_rad: float = 2.0
    fin_wake_fraction: float = 0.2
    stab_area_m2: float = 0.01
    stab_lift_slope_per_rad: float = 3.0
    engine_idle_power_w: float = 0.0
    engine_max_power_w: float = 2000.0
    governor_kp_s_rad: float = 0.01
    governor_ki_per_rad: float = 0.02
    fus_area_x_m2: float = 0.1
    fus_area_y_m2: float = 0.22
    fus_area_z_m2: float = 0.15
    hub_height_m: float = 0.235
    tail_rotor_arm_m: float = 0.91
    tail_rotor_height_m: float = 0.08
    stab_arm_m: float = 0.71
    wake_contraction: float = 0.9
    inflow_newton_damping: float = 0.6
    inflow_full_newton_below: float = 1e-3
    inflow_tolerance: float = 1e-10
    inflow_max_iterations: int = 60
    wake_intensity_max: float = 1.5
    rotating_inertia_kg_m2: float = 0.095
    tail_curve_air_density_kg_m3: float = 1.225
    servo_zero_rad_s: float = 104.0
    servo_pole_rad_s: float = 33.0
    servo_natural_freq_rad_s: float = 36.0
    servo_damping: float = 0.5
    tail_servo_natural_freq_rad_s: float = 2.0 * math.pi * 7.0
    tail_servo_damping: float = 0.6
    collective_limit_rad: float = 0.183
    cyclic_limit_rad: float = 0.096
    tail_pitch_cmd_limit_rad: float = 0.38
    rotor_speed_floor_rad_s: float = 1.0
    air_density_kg_m3: float = 1.151
    gravity_m_s2: float = 9.7917
    joint_offset_m: float = 0.2
    governor_enabled: bool = True
    aero_enabled: bool = True
    servo_dynamics_enabled: bool = True

    def __post_init__(self) -> None:
        positive = {
            "mass_kg": "kg",
            "inertia_xx_kg_m2": "kg m^2",
            "inertia_yy_kg_m2": "kg m^2",
            "inertia_zz_kg_m2": "kg m^2",
            "flybar_lock_number": "-",
            "nominal_rotor_speed_rad_s": "rad/s",
            "main_rotor_radius_m": "m",
            "main_rotor_chord_m": "m",
            "main_rotor_lift_slope_per_rad": "1/rad",
            "main_rotor_ct_max": "-",
            "tail_rotor_radius_m": "m",
            "tail_rotor_chord_m": "m",
            "tail_rotor_lift_slope_per_rad": "1/rad",
            "tail_rotor_ct_max": "-",
            "tail_gear_ratio": "-",
            "engine_gear_ratio": "-",
            "tail_rotor_arm_m": "m",
            "tail_rotor_height_m": "m",
            "inflow_tolerance": "-",
            "inflow_full_newton_below": "-",
            "rotating_inertia_kg_m2": "kg m^2",
            "tail_curve_air_density_kg_m3": "kg/m^3",
            "servo_zero_rad_s": "rad/s",
            "servo_pole_rad_s": "rad/s",
            "servo_natural_freq_rad_s": "rad/s",
            "servo_damping": "-",
            "tail_servo_natural_freq_rad_s": "rad/s",
            "tail_servo_damping": "-",
            "collective_limit_rad": "rad",
            "cyclic_limit_rad": "rad",
            "tail_pitch_cmd_limit_rad": "rad",
            "rotor_speed_floor_rad_s": "rad/s",
            "air_density_kg_m3": "kg/m^3",
            "wake_contraction": "-",
        }
        for name, unit in positive.items():
            require_positive(getattr(self, name), name, unit)
        non_negative = {
            "hub_stiffness_n_m_rad": "N m/rad",
            "lat_cyclic_flap_gain": "rad/rad",
            "lon_cyclic_flap_gain": "rad/rad",
            "flap_speed_scaling": "-",
            "main_rotor_profile_drag": "-",
            "tail_rotor_profile_drag": "-",
            "tail_pitch_trim_rad": "rad",
            "fin_area_m2": "m^2",
            "fin_lift_slope_per_rad": "1/rad",
            "stab_area_m2": "m^2",
            "stab_lift_slope_per_rad": "1/rad",
            "engine_idle_power_w": "W",
            "engine_max_power_w": "W",
            "governor_kp_s_rad": "s/rad",
            "governor_ki_per_rad": "1/rad",
            "fus_area_x_m2": "m^2",
            "fus_area_y_m2": "m^2",
            "fus_area_z_m2": "m^2",
            "hub_height_m": "m",
            "stab_arm_m": "m",
            "wake_intensity_max": "-",
            "gravity_m_s2": "m/s^2",
            "joint_offset_m": "m",
        }
        for name, unit in non_negative.items():
            require_non_negative(getattr(self, name), name, unit)
        _fraction(self.fin_wake_fraction, "fin_wake_fraction", low_open=False)
        _fraction(self.inflow_newton_damping, "inflow_newton_damping", low_open=True)
        _fraction(self.wake_contraction, "wake_contraction", low_open=True)
        if not (isinstance(self.inflow_max_iterations, int) and self.inflow_max_iterations >= 1):
            raise ValueError(
                f"inflow_max_iterations must be an integer >= 1, got {self.inflow_max_iterations!r}"
            )
        if self.engine_idle_power_w > self.engine_max_power_w:
            raise ValueError(
                f"engine_idle_power_w ({self.engine_idle_power_w}) must not exceed "
                f"engine_max_power_w ({self.engine_max_power_w}) [W]"
            )
        for name in ("governor_enabled", "aero_enabled", "servo_dynamics_enabled"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")

    @property
    def sigma_mr(self) -> float:
        """Main-rotor solidity 2 c / (pi R) [-] (2 blades)."""
        return 2.0 * self.main_rotor_chord_m / (math.pi * self.main_rotor_radius_m)

    @property
    def sigma_tr(self) -> float:
        """Tail-rotor solidity 2 c_tr / (pi R_tr) [-] (2 blades)."""
        return 2.0 * self.tail_rotor_chord_m / (math.pi * self.tail_rotor_radius_m)

    @property
    def tail_blockage(self) -> float:
        """Fin blockage factor f_t = 1 - 3/4 S_vf / (pi R_tr^2) [-] (Eq. 15.45, Padfield)."""
        return 1.0 - 0.75 * self.fin_area_m2 / (math.pi * self.tail_rotor_radius_m**2)

    @property
    def hover_induced_velocity_m_s(self) -> float:
        """Momentum-theory hover induced velocity with the wake contraction factor,
        sqrt(m g / (2 eta_w rho pi R^2)) [m/s] (Eq. 15.2 with eta_w of 15.4.1.1)."""
        area = math.pi * self.main_rotor_radius_m**2
        return math.sqrt(
            self.mass_kg * self.gravity_m_s2 / (2.0 * self.wake_contraction * self.air_density_kg_m3 * area)
        )

    def kernel(self) -> XCellKernel:
        """Float-only NamedTuple for the numba kernel (booleans as 0.0/1.0)."""
        values = {k: float(v) for k, v in asdict(self).items()}
        r_mr, r_tr, h_tr = self.main_rotor_radius_m, self.tail_rotor_radius_m, self.tail_rotor_height_m
        return XCellKernel(
            **values,
            sigma_mr=self.sigma_mr,
            sigma_tr=self.sigma_tr,
            disc_area_mr_m2=math.pi * r_mr**2,
            disc_area_tr_m2=math.pi * r_tr**2,
            tail_blockage=self.tail_blockage,
            # Eq. 15.48: g_i, g_f with h_tr in the denominator, as printed ([H] 4.13).
            wake_ratio_start=(self.tail_rotor_arm_m - r_mr - r_tr) / h_tr,
            wake_ratio_full=(self.tail_rotor_arm_m - r_mr + r_tr) / h_tr,
            tail_tip_speed_nominal_m_s=self.tail_gear_ratio * self.nominal_rotor_speed_rad_s * r_tr,
        )
