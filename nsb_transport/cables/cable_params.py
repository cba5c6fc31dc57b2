"""Parameters of the flexible cables and the shared payload (paper Section VI-B, Table I).

Model (decided by the lead, implemented in ``cable_kernel``):

- World frame ENU (z up), gravity along -z, flat ground at z = ``ground_height_m``.
- Each cable: anchor (the spherical joint under helicopter i, moved from outside) -> link ->
  mass 1 -> ... -> mass M -> link -> payload. M + 1 equal Kelvin-Voigt links of rest length
  ``length_m / (M + 1)``: Table I's 6 m / 40 = 0.15 m "spring length" and 39 x 0.0033 kg =
  0.1287 kg "cable total mass". The payload is one point mass shared by all cables.
- Table I's ground constants act per point mass, as in the NeHe rope tutorial the paper's cable
  was inspired by (footnote 4); the payload's are scaled by its mass (see ``AirGroundParams``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from nsb_transport.validation import require_non_negative, require_positive


@dataclass(frozen=True)
class CableParams:
    """One cable (Table I); all cables of a system share it.

    n_masses: point masses per cable (Table I: 39); the cable has n_masses + 1 links.
    length_m: unstretched length anchor -> payload [m] (Section VI-B: 6 m).
    link_mass_kg: mass of each point mass [kg] (Table I: 0.0033).
    diameter_m: cable diameter [m], for the drag area of a link (Table I: 0.004).
    drag_coefficient: drag coefficient of a link seen as a cylinder [-] (Table I: 1.0).
    spring_rate_n_m: stiffness of each link [N/m] (Table I: 10000).
    spring_damping_n_s_m: damping of each link [N s/m] (Table I "spring friction": 0.2).
    damping_along_link: True: Kelvin-Voigt element, the damper acts on the stretch rate only
        (rigid rotations of a link are not damped); False: the NeHe rope's damper, on the full
        relative velocity of the link's ends.
    """

    n_masses: int = 39
    length_m: float = 6.0
    link_mass_kg: float = 0.0033
    diameter_m: float = 0.004
    drag_coefficient: float = 1.0
    spring_rate_n_m: float = 10000.0
    spring_damping_n_s_m: float = 0.2
    damping_along_link: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.n_masses, int) and self.n_masses >= 1):
            raise ValueError(f"n_masses must be an integer >= 1, got {self.n_masses!r}")
        require_positive(self.length_m, "length_m", "m")
        require_positive(self.link_mass_kg, "link_mass_kg", "kg")
        require_non_negative(self.diameter_m, "diameter_m", "m")
        require_non_negative(self.drag_coefficient, "drag_coefficient", "-")
        require_positive(self.spring_rate_n_m, "spring_rate_n_m", "N/m")
        require_non_negative(self.spring_damping_n_s_m, "spring_damping_n_s_m", "N s/m")

    @property
    def rest_length_m(self) -> float:
        """Unstretched length of one link [m]: length_m / (n_masses + 1)."""
        return self.length_m / (self.n_masses + 1)

    @property
    def mass_kg(self) -> float:
        """Mass of the whole cable [kg]."""
        return self.n_masses * self.link_mass_kg


@dataclass(frozen=True)
class PayloadParams:
    """The point-mass payload shared by all cables (Table I).

    mass_kg: payload mass [kg] (4.5). edge_m: edge of the cube [m] (0.25), for its drag area
    (one face, footnote 3) and its ground contact (bottom face). drag_coefficient: [-] (1.05).
    """

    mass_kg: float = 4.5
    edge_m: float = 0.25
    drag_coefficient: float = 1.05

    def __post_init__(self) -> None:
        require_positive(self.mass_kg, "payload mass_kg", "kg")
        require_non_negative(self.edge_m, "payload edge_m", "m")
        require_non_negative(self.drag_coefficient, "payload drag_coefficient", "-")


@dataclass(frozen=True)
class AirGroundParams:
    """Air, gravity and ground (Table I).

    air_density_kg_m3: rho of (18) [kg/m^3] (1.151). gravity_m_s2: [m/s^2] (9.7917).
    air_friction_n_s_m: viscous air friction on every point mass, payload included [N s/m]
        (0.02). air_friction_relative_to_air: False (default): it acts on the velocity over the
        ground, as in the NeHe rope the paper's cable follows, a numerical damping; the wind acts
        through the drag (18) alone, as Section VI-B says. True: on v - wind; then an 8.5 m/s wind
        pulls 0.17 N on every 3.3 g mass, 27 N on 4 x 39 masses, 4 times the drag (18) of the
        cables and payload together, which the paper does not describe.
    ground_repulsion_n_m: upward force per metre of penetration [N/m] (100).
    ground_friction_n_s_m: viscous friction on the horizontal velocity while in contact [N s/m]
        (0.2). ground_absorption_n_s_m: viscous force on the vertical velocity while in contact
        and moving into the ground [N s/m] (2). These three are per point mass (NeHe rope).
    ground_height_m: height of the ground plane [m, ENU z] (0).
    ground_scale_with_mass: True: the payload's three ground constants are multiplied by
        payload mass / link mass (1364 for Table I), so it sinks by the same static penetration
        m g / k as a cable mass (0.32 mm) instead of 0.44 m; False: used as they are.
    drag_enabled: apply the drag (18) on links and payload (False only for tests).
    """

    air_density_kg_m3: float = 1.151
    gravity_m_s2: float = 9.7917
    air_friction_n_s_m: float = 0.02
    air_friction_relative_to_air: bool = False
    ground_repulsion_n_m: float = 100.0
    ground_friction_n_s_m: float = 0.2
    ground_absorption_n_s_m: float = 2.0
    ground_height_m: float = 0.0
    ground_scale_with_mass: bool = True
    drag_enabled: bool = True

    def __post_init__(self) -> None:
        require_non_negative(self.air_density_kg_m3, "air_density_kg_m3", "kg/m^3")
        require_non_negative(self.gravity_m_s2, "gravity_m_s2", "m/s^2")
        require_non_negative(self.air_friction_n_s_m, "air_friction_n_s_m", "N s/m")
        require_non_negative(self.ground_repulsion_n_m, "ground_repulsion_n_m", "N/m")
        require_non_negative(self.ground_friction_n_s_m, "ground_friction_n_s_m", "N s/m")
        require_non_negative(self.ground_absorption_n_s_m, "ground_absorption_n_s_m", "N s/m")
        if not math.isfinite(self.ground_height_m):
            raise ValueError(f"ground_height_m must be finite [m], got {self.ground_height_m!r}")


class CableKernelParams(NamedTuple):
    """Floats the cable kernel reads (SI units; flags as 0.0/1.0)."""

    n_masses: float
    rest_length_m: float
    link_mass_kg: float
    spring_rate_n_m: float
    spring_damping_n_s_m: float
    damping_along_link: float
    link_drag_n_s2_m2: float  # 0.5 rho cd A of a link (0 if drag off), (18)
    payload_mass_kg: float
    payload_half_edge_m: float
    payload_drag_n_s2_m2: float  # 0.5 rho cd A of the payload (0 if drag off), (18)
    gravity_m_s2: float
    air_friction_n_s_m: float
    air_friction_relative_to_air: float
    ground_repulsion_n_m: float
    ground_friction_n_s_m: float
    ground_absorption_n_s_m: float
    ground_height_m: float
    payload_ground_scale: float  # multiplies the ground constants for the payload


@dataclass(frozen=True)
class CableSystemParams:
    """Cables + payload + environment together; ``kernel()`` gives the kernel's NamedTuple."""

    cable: CableParams = CableParams()
    payload: PayloadParams = PayloadParams()
    env: AirGroundParams = AirGroundParams()

    def kernel(self) -> CableKernelParams:
        """Flattened parameters for ``cable_kernel`` (SI units)."""
        c, p, e = self.cable, self.payload, self.env
        drag_on = 1.0 if e.drag_enabled else 0.0
        # (18) with footnote 3: constant areas, cylinder lateral area d * l0 and cube face edge^2.
        link_area_m2 = c.diameter_m * c.rest_length_m
        payload_area_m2 = p.edge_m * p.edge_m
        return CableKernelParams(
            n_masses=float(c.n_masses),
            rest_length_m=c.rest_length_m,
            link_mass_kg=c.link_mass_kg,
            spring_rate_n_m=c.spring_rate_n_m,
            spring_damping_n_s_m=c.spring_damping_n_s_m,
            damping_along_link=1.0 if c.damping_along_link else 0.0,
            link_drag_n_s2_m2=drag_on * 0.5 * e.air_density_kg_m3 * c.drag_coefficient * link_area_m2,
            payload_mass_kg=p.mass_kg,
            payload_half_edge_m=0.5 * p.edge_m,
            payload_drag_n_s2_m2=drag_on * 0.5 * e.air_density_kg_m3 * p.drag_coefficient * payload_area_m2,
            gravity_m_s2=e.gravity_m_s2,
            air_friction_n_s_m=e.air_friction_n_s_m,
            air_friction_relative_to_air=1.0 if e.air_friction_relative_to_air else 0.0,
            ground_repulsion_n_m=e.ground_repulsion_n_m,
            ground_friction_n_s_m=e.ground_friction_n_s_m,
            ground_absorption_n_s_m=e.ground_absorption_n_s_m,
            ground_height_m=e.ground_height_m,
            payload_ground_scale=p.mass_kg / c.link_mass_kg if e.ground_scale_with_mass else 1.0,
        )

    def max_frequency_rad_s(self, n_cables: int = 8) -> float:
        """Upper bound [rad/s] on the highest undamped mode (Gershgorin on K / m).

        A cable mass sees two links (4 k / m) and the ground (k_g / m): 2 sqrt(k/m) = 3482 rad/s
        for Table I, 3486 with the ground. The payload (n_cables links) is far slower.
        """
        c, e = self.cable, self.env
        kg = e.ground_repulsion_n_m
        scale = self.payload.mass_kg / c.link_mass_kg if e.ground_scale_with_mass else 1.0
        omega2_mass = (4.0 * c.spring_rate_n_m + kg) / c.link_mass_kg
        omega2_payload = (2.0 * n_cables * c.spring_rate_n_m + kg * scale) / self.payload.mass_kg
        return math.sqrt(max(omega2_mass, omega2_payload))

    def max_damping_rate_1_s(self, n_cables: int = 8) -> float:
        """Upper bound [1/s] on the fastest viscous decay rate (Gershgorin on C / m)."""
        c, e = self.cable, self.env
        viscous = e.air_friction_n_s_m + e.ground_absorption_n_s_m + e.ground_friction_n_s_m
        scale = self.payload.mass_kg / c.link_mass_kg if e.ground_scale_with_mass else 1.0
        rate_mass = (4.0 * c.spring_damping_n_s_m + viscous) / c.link_mass_kg
        rate_payload = (2.0 * n_cables * c.spring_damping_n_s_m + viscous * scale) / self.payload.mass_kg
        return max(rate_mass, rate_payload)

    def stable_substeps(self, dt_s: float, max_omega_h: float = 1.25, n_cables: int = 8) -> int:
        """Sub-steps per outer step dt_s [s] for the kernel's velocity Verlet to be stable.

        Verlet is stable for omega h < 2; we ask omega h <= max_omega_h (default 1.25, a margin
        of 1.6 on the Gershgorin bound, itself above the true highest mode) and (damping rate)
        h <= max_omega_h. Table I at dt = 1 ms: 3 sub-steps (h = 0.33 ms, omega h = 1.16).
        """
        require_positive(dt_s, "dt_s", "s")
        if not (0.0 < max_omega_h < 2.0):
            raise ValueError(f"max_omega_h must be in (0, 2) (Verlet limit), got {max_omega_h!r}")
        rate = max(self.max_frequency_rad_s(n_cables), self.max_damping_rate_1_s(n_cables))
        return max(1, math.ceil(dt_s * rate / max_omega_h - 1e-9))
