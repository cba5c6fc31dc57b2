"""Parameters of the quadrotor vehicle kind: the Holybro X500 as PX4 simulates it.

Source: PX4's Gazebo model of the X500 (PX4/PX4-gazebo-models, ``models/x500_base/model.sdf``
and ``models/x500/model.sdf``, summarised in ``/work/shared/reference/quadrotor-x500.md``), the
airframe PX4 SITL users fly; its motors are Gazebo's MulticopterMotorModel. Values marked [SDF]
are that file's; [GZ] the MulticopterMotorModel's own behaviour; [PX4] the x500 SITL airframe
(4001_gz_x500); [here] this project's choice where the model leaves one open.

Geometry is given in the model's frame (x forward, y left, z up); the dynamics kernel works in
FRD body axes and NED navigation axes like the X-Cell's (``rotor_positions_frd_m``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from nsb_transport.validation import require_non_negative, require_positive

ROTOR_COUNT = 4
# [SDF] rotor hubs (x, y) signs in the model frame (FLU) and turning directions (+1 ccw seen
# from above, -1 cw): rotor 0 front right ccw, 1 back left ccw, 2 front left cw, 3 back right cw.
ROTOR_SIGN_X = (1.0, -1.0, 1.0, -1.0)
ROTOR_SIGN_Y_FLU = (-1.0, 1.0, 1.0, -1.0)
ROTOR_TURNING_DIRECTION = (1.0, 1.0, -1.0, -1.0)


class QuadrotorKernel(NamedTuple):
    """Float-only view of ``QuadrotorParams`` for the numba kernel: the composite rigid body
    about its c.g. and the rotor constants (units in the names)."""

    mass_kg: float
    inertia_xx_kg_m2: float
    inertia_yy_kg_m2: float
    inertia_zz_kg_m2: float
    rotor_arm_x_m: float
    rotor_arm_y_m: float
    rotor_z_frd_m: float
    motor_constant_n_s2: float
    moment_constant_m: float
    max_rotor_speed_rad_s: float
    idle_rotor_speed_rad_s: float
    motor_time_constant_up_s: float
    motor_time_constant_down_s: float
    rotor_drag_coefficient_n_s2_m: float
    rolling_moment_coefficient_n_s2: float
    axial_thrust_loss_speed_m_s: float
    drag_area_x_m2: float
    drag_area_y_m2: float
    drag_area_z_m2: float
    air_density_kg_m3: float
    gravity_m_s2: float
    joint_offset_m: float
    aero_enabled: float
    rotors_enabled: float


@dataclass(frozen=True)
class QuadrotorParams:
    """X500 quadrotor model parameters, SI units.

    Body [SDF]: base_mass_kg 2.0 and base_inertia_{xx,yy,zz}_kg_m2 0.021667, 0.021667, 0.040
    about the base c.g. (no products); four rotor links of rotor_mass_kg 0.016077 with
    rotor_inertia_{xx,yy,zz}_kg_m2 3.846e-7, 2.612e-5, 2.650e-5 (a blade along the link's x).
    The model is one rigid body (``mass_kg`` 2.064): the rotors count as point masses at their
    hubs plus their own inertia, the in-plane part averaged over a turn ((Ixx + Iyy) / 2); the
    gyroscopic and spin-up torques of the rotors are not modelled (rotor Izz 2.65e-5 kg m^2 is
    0.06 % of the body's).
    Geometry [SDF]: rotor_arm_x_m 0.174, rotor_arm_y_m 0.174 (hub |x|, |y|), rotor_height_m 0.06
    (hub plane above the base c.g.); signs and turning directions: ``ROTOR_SIGN_*``,
    ``ROTOR_TURNING_DIRECTION``.
    Motors [SDF]: motor_constant_n_s2 k_f 8.54858e-6 (thrust k_f w^2, w in rad/s);
    moment_constant_m 0.016 (reaction torque per thrust, against the turning direction);
    max_rotor_speed_rad_s 1000; motor_time_constant_up_s 0.0125 and motor_time_constant_down_s
    0.025 (first-order lag of the rotor speed, the constant chosen by the sign of the change).
    idle_rotor_speed_rad_s 150 [PX4]: rotor speed at command 0 (SIM_GZ_EC_MIN; SIM_GZ_EC_MAX is
    max_rotor_speed_rad_s); command u in [0, 1] asks for idle + u (max - idle) rad/s.
    Rotor aerodynamics: rotor_drag_coefficient_n_s2_m 8.06428e-5 [SDF] (force -w c_d v_perp at
    the hub, v_perp the hub's air velocity in the rotor plane: induced drag and blade flapping,
    Martin and Salaun 2010); rolling_moment_coefficient_n_s2 1e-6 [SDF] (moment -w c_r v_perp,
    as Gazebo applies it: along the in-plane air velocity for either turning direction);
    axial_thrust_loss_speed_m_s 25 [GZ]: thrust scaled by clamp(1 - |v_axial| / 25, 0, 1) with
    v_axial the hub's air velocity along the rotor axis (Gazebo's "at 25 m/s the rotor will not
    produce any force anymore", for climb and descent alike).
    Body drag [here] (the model has none): quadratic flat-plate drag of the frame,
    -1/2 rho C_D A_k v_k |v| per body axis, body_drag_coefficient 1.17 (flat plate normal to
    the flow, Hoerner, Fluid-Dynamic Drag, 1965, ch. 3) on the faces of the SDF's
    0.354 x 0.354 x 0.05 m collision box: body_area_x_m2 = body_area_y_m2 0.0177 (side face),
    body_area_z_m2 0.1253 (top face). No download of the rotor wake on the frame.
    air_density_kg_m3 1.151, gravity_m_s2 9.7917: the seed paper's Table I, as the X-Cell (the
    SDF's k_f is a constant: it is not scaled with density).
    joint_offset_m 0.1 [here]: spherical cable joint on the body z axis below the c.g. (below
    the frame, between the landing legs).
    aero_enabled: False switches off rotor drag, rolling moment, axial thrust loss and body drag.
    rotors_enabled: False switches off thrust and reaction torques and freezes the rotor speeds;
        with both off the model is a bare rigid body under gravity and the load.
    """

    base_mass_kg: float = 2.0
    base_inertia_xx_kg_m2: float = 0.021667
    base_inertia_yy_kg_m2: float = 0.021667
    base_inertia_zz_kg_m2: float = 0.040
    rotor_mass_kg: float = 0.016077
    rotor_inertia_xx_kg_m2: float = 3.846e-7
    rotor_inertia_yy_kg_m2: float = 2.612e-5
    rotor_inertia_zz_kg_m2: float = 2.650e-5
    rotor_arm_x_m: float = 0.174
    rotor_arm_y_m: float = 0.174
    rotor_height_m: float = 0.06
    motor_constant_n_s2: float = 8.54858e-6
    moment_constant_m: float = 0.016
    max_rotor_speed_rad_s: float = 1000.0
    idle_rotor_speed_rad_s: float = 150.0
    motor_time_constant_up_s: float = 0.0125
    motor_time_constant_down_s: float = 0.025
    rotor_drag_coefficient_n_s2_m: float = 8.06428e-5
    rolling_moment_coefficient_n_s2: float = 1e-6
    axial_thrust_loss_speed_m_s: float = 25.0
    body_drag_coefficient: float = 1.17
    body_area_x_m2: float = 0.354 * 0.05
    body_area_y_m2: float = 0.354 * 0.05
    body_area_z_m2: float = 0.354 * 0.354
    air_density_kg_m3: float = 1.151
    gravity_m_s2: float = 9.7917
    joint_offset_m: float = 0.1
    aero_enabled: bool = True
    rotors_enabled: bool = True

    def __post_init__(self) -> None:
        positive = {
            "base_mass_kg": "kg",
            "base_inertia_xx_kg_m2": "kg m^2",
            "base_inertia_yy_kg_m2": "kg m^2",
            "base_inertia_zz_kg_m2": "kg m^2",
            "rotor_arm_x_m": "m",
            "rotor_arm_y_m": "m",
            "motor_constant_n_s2": "N s^2",
            "max_rotor_speed_rad_s": "rad/s",
            "motor_time_constant_up_s": "s",
            "motor_time_constant_down_s": "s",
            "axial_thrust_loss_speed_m_s": "m/s",
            "air_density_kg_m3": "kg/m^3",
        }
        for name, unit in positive.items():
            require_positive(getattr(self, name), name, unit)
        non_negative = {
            "rotor_mass_kg": "kg",
            "rotor_inertia_xx_kg_m2": "kg m^2",
            "rotor_inertia_yy_kg_m2": "kg m^2",
            "rotor_inertia_zz_kg_m2": "kg m^2",
            "rotor_height_m": "m",
            "moment_constant_m": "m",
            "idle_rotor_speed_rad_s": "rad/s",
            "rotor_drag_coefficient_n_s2_m": "N s^2/m",
            "rolling_moment_coefficient_n_s2": "N s^2",
            "body_drag_coefficient": "-",
            "body_area_x_m2": "m^2",
            "body_area_y_m2": "m^2",
            "body_area_z_m2": "m^2",
            "gravity_m_s2": "m/s^2",
            "joint_offset_m": "m",
        }
        for name, unit in non_negative.items():
            require_non_negative(getattr(self, name), name, unit)
        if self.idle_rotor_speed_rad_s >= self.max_rotor_speed_rad_s:
            raise ValueError(
                f"idle_rotor_speed_rad_s ({self.idle_rotor_speed_rad_s}) must be below "
                f"max_rotor_speed_rad_s ({self.max_rotor_speed_rad_s}) [rad/s]"
            )
        for name in ("aero_enabled", "rotors_enabled"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")

    @property
    def mass_kg(self) -> float:
        """Whole vehicle: base and four rotors [kg]."""
        return self.base_mass_kg + ROTOR_COUNT * self.rotor_mass_kg

    @property
    def cg_height_m(self) -> float:
        """Height of the vehicle's c.g. above the base c.g. (the rotors sit higher) [m]."""
        return ROTOR_COUNT * self.rotor_mass_kg * self.rotor_height_m / self.mass_kg

    @property
    def inertia_kg_m2(self) -> tuple[float, float, float]:
        """Principal moments (xx, yy, zz) of the whole vehicle about its c.g. [kg m^2] (the
        products vanish by the rotors' symmetry)."""
        h = self.cg_height_m
        dz = self.rotor_height_m - h
        x, y, m = self.rotor_arm_x_m, self.rotor_arm_y_m, self.rotor_mass_kg
        in_plane = 0.5 * (self.rotor_inertia_xx_kg_m2 + self.rotor_inertia_yy_kg_m2)
        base_shift = self.base_mass_kg * h * h
        xx = self.base_inertia_xx_kg_m2 + base_shift + ROTOR_COUNT * (in_plane + m * (y * y + dz * dz))
        yy = self.base_inertia_yy_kg_m2 + base_shift + ROTOR_COUNT * (in_plane + m * (x * x + dz * dz))
        zz = self.base_inertia_zz_kg_m2 + ROTOR_COUNT * (self.rotor_inertia_zz_kg_m2 + m * (x * x + y * y))
        return xx, yy, zz

    @property
    def rotor_positions_frd_m(self) -> np.ndarray:
        """Hub positions (4, 3) relative to the c.g., FRD body axes [m]."""
        z = -(self.rotor_height_m - self.cg_height_m)
        return np.array(
            [
                [sx * self.rotor_arm_x_m, -sy * self.rotor_arm_y_m, z]
                for sx, sy in zip(ROTOR_SIGN_X, ROTOR_SIGN_Y_FLU, strict=True)
            ]
        )

    @property
    def max_rotor_thrust_n(self) -> float:
        """Static thrust of one rotor at max_rotor_speed_rad_s [N]."""
        return self.motor_constant_n_s2 * self.max_rotor_speed_rad_s**2

    @property
    def idle_rotor_thrust_n(self) -> float:
        """Static thrust of one rotor at idle_rotor_speed_rad_s [N]."""
        return self.motor_constant_n_s2 * self.idle_rotor_speed_rad_s**2

    @property
    def max_thrust_n(self) -> float:
        """Static thrust of all rotors at full speed [N]."""
        return ROTOR_COUNT * self.max_rotor_thrust_n

    @property
    def thrust_to_weight(self) -> float:
        """Full static thrust over the vehicle's weight [-]."""
        return self.max_thrust_n / (self.mass_kg * self.gravity_m_s2)

    def load_capacity_n(self, thrust_usable_fraction: float) -> float:
        """Largest vertical load at the joint [N] a hover holds with at most
        ``thrust_usable_fraction`` of max_thrust_n in use."""
        return max(thrust_usable_fraction * self.max_thrust_n - self.mass_kg * self.gravity_m_s2, 0.0)

    def kernel(self) -> QuadrotorKernel:
        """Float-only NamedTuple for the numba kernel (booleans as 0.0/1.0)."""
        values = asdict(self)
        xx, yy, zz = self.inertia_kg_m2
        cd = self.body_drag_coefficient
        names = QuadrotorKernel._fields
        derived = {
            "mass_kg": self.mass_kg,
            "inertia_xx_kg_m2": xx,
            "inertia_yy_kg_m2": yy,
            "inertia_zz_kg_m2": zz,
            "rotor_z_frd_m": -(self.rotor_height_m - self.cg_height_m),
            "drag_area_x_m2": cd * self.body_area_x_m2,
            "drag_area_y_m2": cd * self.body_area_y_m2,
            "drag_area_z_m2": cd * self.body_area_z_m2,
        }
        return QuadrotorKernel(**{k: float(derived[k] if k in derived else values[k]) for k in names})


def rotor_speed_command(rotor_speed_rad_s: float, params: QuadrotorParams) -> float:
    """Normalised motor command [-] that asks for ``rotor_speed_rad_s`` [rad/s] (may lie
    outside [0, 1] for speeds outside idle..max)."""
    span = params.max_rotor_speed_rad_s - params.idle_rotor_speed_rad_s
    return (rotor_speed_rad_s - params.idle_rotor_speed_rad_s) / span


def hover_rotor_speed_rad_s(thrust_per_rotor_n: float, params: QuadrotorParams) -> float:
    """Static rotor speed that gives ``thrust_per_rotor_n`` [N] (w = sqrt(T / k_f)) [rad/s]."""
    return math.sqrt(max(thrust_per_rotor_n, 0.0) / params.motor_constant_n_s2)
