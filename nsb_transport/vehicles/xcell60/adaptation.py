"""Adaptation stage of the X-Cell .60 helicopter (paper Section VI-C, Fig. 4).

The velocity command v_c = [x', y', z', psi'] is rotated into the heading frame of the vehicle
(roll and pitch ignored, VI-C), then a PID cascade (the paper points to its refs. [21], [22]
without giving gains; the structure and every gain here are this project's choice) produces the
five X-Cell commands:

* vertical velocity PID -> collective, around the trim collective;
* forward / lateral velocity PI -> desired pitch / roll, around the trim attitude, bounded;
  attitude P + body-rate D -> longitudinal / lateral cyclic, around the trim cyclic;
* heading-rate PI -> tail-rotor pitch command, around the trim tail pitch;
* a constant rotor-speed set-point for the onboard governor, which sets the throttle.

Each command is saturated at the input ranges of [H] 15.5 (xcell60-model.md section 6); the
integrators stop when their output is saturated and the error pushes further (conditional
integration anti-windup), and the velocity integrators also stop when the tilt bound clips.

Sign conventions (the model's, expressed in the FLU/ENU state): positive longitudinal cyclic
raises the nose (FLU pitch decreases), positive lateral cyclic rolls right (FLU roll increases),
positive tail pitch yaws the nose right (ENU heading decreases), positive collective climbs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from nsb_transport.vehicles.adaptation import VehicleState
from nsb_transport.vehicles.xcell60 import adaptation_kernel as ak
from nsb_transport.vehicles.xcell60.params import XCellParams
from nsb_transport.vehicles.xcell60.trim import Trim, hover_trim


@dataclass(frozen=True)
class XCellAdaptationParams:
    """Gains, limits and time constants of the X-Cell adaptation stage (SI units).

    Tuned on the linearised closed loop (servos, flapping and governor included) and on the
    testbed; chosen for damping rather than speed, since the loops must also carry a cable load
    with ~0.2 Hz pendulum modes under a 60 Hz outer controller.

    Vertical velocity loop (collective = trim + kp e + ki int e - kd a_z, e = z'_c - z' [m/s]):
      climb_kp_rad_s_m 0.05: collective per vertical-speed error [rad/(m/s)]. The hover heave
          derivative Z_col ~ 139 m/s^2/rad makes this a ~7 rad/s velocity loop.
      climb_ki_rad_m 0.12: collective per integrated vertical-speed error [rad/m]; absorbs the
          weight change of a cable load and the rotor-speed droop of the governor. As a height
          spring it is ~8.2 kg x 139 x 0.12 = 140 N/m: it must be comparable to the Table I
          cable's differential stiffness (~330 N/m) or the load distribution (7) crawls;
          with kp it gives a damping ratio ~0.85 (~0.45 and 30 % climb overshoot at ki 0.15,
          kp 0.03).
      climb_kd_rad_s2_m 0.002: collective per measured vertical acceleration [rad/(m/s^2)]
          (derivative on the measurement, so a command step gives no kick).
      accel_filter_time_constant_s 0.02: first-order filter on the differentiated vertical
          speed [s].
    Horizontal velocity loops (heading frame; desired tilt = trim + (kp e + ki int e) / g):
      speed_kp_per_s 1.8: desired acceleration per speed error [(m/s^2)/(m/s)].
      speed_ki_per_s2 0.3: desired acceleration per integrated speed error [(m/s^2)/m];
          absorbs drag, wind and the horizontal pull of a cable.
      max_tilt_rad 20 deg (0.349): bound on the desired |roll| and |pitch| [rad].
    Attitude loops (lon cyclic = trim - kp (pitch_des - pitch) + kd q,
    lat cyclic = trim + kp (roll_des - roll) - kd p; FLU angles and rates):
      attitude_kp_rad_rad 0.07: cyclic per attitude error [rad/rad]. Full cyclic gives ~3.4
          rad/s of steady rate, so a ~2.5 rad/s attitude loop; above ~0.1 the servo lag
          (36 rad/s) and the flap lag (tau_e 0.12 s) destabilise the 2-3 Hz rotor-fuselage
          modes.
      attitude_rate_kd_s -0.01: cyclic per body rate [rad/(rad/s)]; may be negative. The
          flybar already damps the body rate strongly (the -q, -p terms of the flap
          equations); at the rotor-fuselage frequency the servo and flap lags exceed 90 deg,
          so rate feedback with the damping sign removes damping there, and this small
          opposite-sign term adds it (minimum closed-loop damping ratio 0.38; 0.19 with kd = 0,
          0.03 with kd = +0.01).
    Heading-rate loop (tail pitch = trim - kp e - ki int e, e = psi'_c - psi' [rad/s]):
      yaw_rate_kp_s 0.07: tail pitch per heading-rate error [rad/(rad/s)]; the tail gives
          ~137 rad/s^2 of yaw acceleration per rad, so a ~10 rad/s loop.
      yaw_rate_ki_rad_rad 0.15: tail pitch per integrated heading-rate error [rad/rad];
          absorbs the rotor-torque change with collective and the weathervaning in wind.
    rotor_speed_cmd_rad_s 167: governor set-point Omega_c [rad/s] ([H] nominal rotor speed).
    """

    climb_kp_rad_s_m: float = 0.05
    climb_ki_rad_m: float = 0.12
    climb_kd_rad_s2_m: float = 0.002
    accel_filter_time_constant_s: float = 0.02
    speed_kp_per_s: float = 1.8
    speed_ki_per_s2: float = 0.3
    max_tilt_rad: float = math.radians(20.0)
    attitude_kp_rad_rad: float = 0.07
    attitude_rate_kd_s: float = -0.01
    yaw_rate_kp_s: float = 0.07
    yaw_rate_ki_rad_rad: float = 0.15
    rotor_speed_cmd_rad_s: float = 167.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"{f.name} must be a finite number, got {value!r}")
            if f.name != "attitude_rate_kd_s" and value < 0.0:
                raise ValueError(f"{f.name} must be >= 0, got {value!r}")
        for name in ("accel_filter_time_constant_s", "rotor_speed_cmd_rad_s"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0.0 < self.max_tilt_rad < 0.5 * math.pi:
            raise ValueError(f"max_tilt_rad must lie in (0, pi/2) rad, got {self.max_tilt_rad!r}")


class XCellAdaptation:
    """X-Cell adaptation stage: ``update(v_c, state, dt_s)`` -> commands (5,) =
    [collective_rad, lon_cyclic_rad, lat_cyclic_rad, tail_pitch_cmd_rad, rotor_speed_cmd_rad_s],
    the command vector of the X-Cell model with its governor on.

    trim: feed-forward commands and attitude (default: the no-load hover trim of ``heli``);
    heli: the model parameters whose input ranges bound the commands and whose gravity turns
    accelerations into tilt. Implements ``VehicleAdapter``. The arithmetic lives in
    ``xcell_adaptation_kernel.update``; ``memory`` and ``constants`` are its arrays.
    """

    kind = "xcell60"
    command_size = 5

    def __init__(
        self,
        params: XCellAdaptationParams | None = None,
        trim: Trim | None = None,
        heli: XCellParams | None = None,
    ) -> None:
        self.params = params or XCellAdaptationParams()
        heli = heli or XCellParams()
        trim = trim or hover_trim(heli)
        self.trim = trim
        p = self.params
        k = np.zeros(ak.CONSTANTS_SIZE)
        k[ak.K_CLIMB_KP] = p.climb_kp_rad_s_m
        k[ak.K_CLIMB_KI] = p.climb_ki_rad_m
        k[ak.K_CLIMB_KD] = p.climb_kd_rad_s2_m
        k[ak.K_ACCEL_TAU] = p.accel_filter_time_constant_s
        k[ak.K_SPEED_KP] = p.speed_kp_per_s
        k[ak.K_SPEED_KI] = p.speed_ki_per_s2
        k[ak.K_TILT_MAX] = p.max_tilt_rad
        k[ak.K_ATT_KP] = p.attitude_kp_rad_rad
        k[ak.K_ATT_RATE_KD] = p.attitude_rate_kd_s
        k[ak.K_YAW_KP] = p.yaw_rate_kp_s
        k[ak.K_YAW_KI] = p.yaw_rate_ki_rad_rad
        k[ak.K_COL_LIMIT] = heli.collective_limit_rad
        k[ak.K_CYC_LIMIT] = heli.cyclic_limit_rad
        k[ak.K_TAIL_LIMIT] = heli.tail_pitch_cmd_limit_rad
        k[ak.K_INV_G] = 1.0 / heli.gravity_m_s2
        k[ak.K_COL_TRIM] = trim.collective_rad
        k[ak.K_LON_TRIM] = trim.lon_cyclic_rad
        k[ak.K_LAT_TRIM] = trim.lat_cyclic_rad
        k[ak.K_TAIL_TRIM] = trim.tail_pitch_cmd_rad
        k[ak.K_ROLL_TRIM] = trim.roll_rad
        k[ak.K_PITCH_TRIM] = -trim.pitch_rad  # FRD pitch -> FLU pitch
        k[ak.K_ROTOR_CMD] = p.rotor_speed_cmd_rad_s
        self.constants = k
        self.memory = np.zeros(ak.MEMORY_SIZE)
        self.reset(None)

    def reset(self, state: VehicleState | None) -> None:
        """Zero the integrators and the acceleration estimate; with a state, start the
        differentiator from its vertical speed (no kick on the first update)."""
        self.memory[:] = 0.0
        if state is not None:
            self.memory[ak.M_VZ_PREV] = state.velocity_m_s[2]
            self.memory[ak.M_HAS_PREV] = 1.0

    @property
    def climb_integral_rad(self) -> float:
        """Collective offset from the vertical-speed integral [rad]."""
        return float(self.memory[ak.M_CLIMB_INTEGRAL])

    @property
    def forward_integral_m_s2(self) -> float:
        """Desired forward acceleration from the forward-speed integral [m/s^2]."""
        return float(self.memory[ak.M_FORWARD_INTEGRAL])

    @property
    def left_integral_m_s2(self) -> float:
        """Desired leftward acceleration from the lateral-speed integral [m/s^2]."""
        return float(self.memory[ak.M_LEFT_INTEGRAL])

    @property
    def yaw_integral_rad(self) -> float:
        """Tail-pitch offset from the heading-rate integral [rad]."""
        return float(self.memory[ak.M_YAW_INTEGRAL])

    def update(self, v_c: np.ndarray, state: VehicleState, dt_s: float) -> np.ndarray:
        """Velocity command v_c (4,) [m/s, ENU; rad/s] and measured state -> saturated commands
        (5,) [rad, rad, rad, rad, rad/s]; dt_s > 0 [s] is the time since the last call."""
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0 s, got {dt_s!r}")
        return ak.update(
            np.asarray(v_c, dtype=float),
            np.asarray(state.velocity_m_s, dtype=float),
            state.roll_rad,
            state.pitch_rad,
            state.yaw_rad,
            np.asarray(state.body_rates_rad_s, dtype=float),
            self.memory,
            self.constants,
            dt_s,
        )
