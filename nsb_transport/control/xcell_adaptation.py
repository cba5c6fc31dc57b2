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

from nsb_transport.control.adaptation import VehicleState
from nsb_transport.vehicles.trim import Trim, hover_trim
from nsb_transport.vehicles.xcell60_params import XCellParams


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


def _clip(value: float, limit: float) -> float:
    return limit if value > limit else -limit if value < -limit else value


def _winds_up(unsaturated: float, limit: float, push: float) -> bool:
    """Whether integrating a term of sign ``push`` would drive an output already beyond
    +-limit further out (conditional-integration anti-windup)."""
    return (unsaturated >= limit and push > 0.0) or (unsaturated <= -limit and push < 0.0)


class XCellAdaptation:
    """X-Cell adaptation stage: ``update(v_c, state, dt_s)`` -> commands (5,) =
    [collective_rad, lon_cyclic_rad, lat_cyclic_rad, tail_pitch_cmd_rad, rotor_speed_cmd_rad_s],
    the command vector of the X-Cell model with its governor on.

    trim: feed-forward commands and attitude (default: the no-load hover trim of ``heli``);
    heli: the model parameters whose input ranges bound the commands and whose gravity turns
    accelerations into tilt. Implements ``VehicleAdapter``.
    """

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
        self._col_limit = heli.collective_limit_rad
        self._cyc_limit = heli.cyclic_limit_rad
        self._tail_limit = heli.tail_pitch_cmd_limit_rad
        self._inv_g = 1.0 / heli.gravity_m_s2
        self._col_trim = float(trim.collective_rad)
        self._lon_trim = float(trim.lon_cyclic_rad)
        self._lat_trim = float(trim.lat_cyclic_rad)
        self._tail_trim = float(trim.tail_pitch_cmd_rad)
        self._roll_trim = float(trim.roll_rad)
        self._pitch_trim = -float(trim.pitch_rad)  # FRD pitch -> FLU pitch
        self._gains = (
            p.climb_kp_rad_s_m,
            p.climb_ki_rad_m,
            p.climb_kd_rad_s2_m,
            p.accel_filter_time_constant_s,
            p.speed_kp_per_s,
            p.speed_ki_per_s2,
            p.max_tilt_rad,
            p.attitude_kp_rad_rad,
            p.attitude_rate_kd_s,
            p.yaw_rate_kp_s,
            p.yaw_rate_ki_rad_rad,
        )
        self._rotor_cmd = p.rotor_speed_cmd_rad_s
        self.reset(None)

    def reset(self, state: VehicleState | None) -> None:
        """Zero the integrators and the acceleration estimate; with a state, start the
        differentiator from its vertical speed (no kick on the first update)."""
        self.climb_integral_rad = 0.0  # collective offset from the integral term [rad]
        self.forward_integral_m_s2 = 0.0  # desired forward acceleration from the integral [m/s^2]
        self.left_integral_m_s2 = 0.0  # desired leftward acceleration from the integral [m/s^2]
        self.yaw_integral_rad = 0.0  # tail-pitch offset from the integral term [rad]
        self._accel_z_m_s2 = 0.0
        self._vz_prev = None if state is None else float(state.velocity_m_s[2])

    def update(self, v_c: np.ndarray, state: VehicleState, dt_s: float) -> np.ndarray:
        """Velocity command v_c (4,) [m/s, ENU; rad/s] and measured state -> saturated commands
        (5,) [rad, rad, rad, rad, rad/s]; dt_s > 0 [s] is the time since the last call."""
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0 s, got {dt_s!r}")
        kz_p, kz_i, kz_d, tau_a, kv_p, kv_i, tilt_max, ka_p, ka_d, kr_p, kr_i = self._gains
        vx_c, vy_c, vz_c, yaw_rate_c = float(v_c[0]), float(v_c[1]), float(v_c[2]), float(v_c[3])
        vx, vy, vz = state.velocity_m_s
        roll = state.roll_rad
        pitch = state.pitch_rad
        p, q, r = state.body_rates_rad_s

        # VI-C: command and measured velocity in the heading frame (forward, left).
        c = math.cos(state.yaw_rad)
        s = math.sin(state.yaw_rad)
        err_fwd = c * (vx_c - vx) + s * (vy_c - vy)
        err_left = c * (vy_c - vy) - s * (vx_c - vx)

        # Vertical speed -> collective; D on the filtered measured acceleration.
        if self._vz_prev is not None:
            raw = (vz - self._vz_prev) / dt_s
            self._accel_z_m_s2 += dt_s / (tau_a + dt_s) * (raw - self._accel_z_m_s2)
        self._vz_prev = vz
        err_z = vz_c - vz
        col_free = kz_p * err_z + self.climb_integral_rad - kz_d * self._accel_z_m_s2
        col_unsat = self._col_trim + col_free
        if not _winds_up(col_unsat, self._col_limit, err_z):
            self.climb_integral_rad += kz_i * err_z * dt_s

        # Horizontal speed -> desired tilt (forward acceleration needs the nose down: FLU
        # pitch > 0; leftward acceleration needs the left side down: roll < 0).
        pitch_unsat = self._pitch_trim + (kv_p * err_fwd + self.forward_integral_m_s2) * self._inv_g
        roll_unsat = self._roll_trim - (kv_p * err_left + self.left_integral_m_s2) * self._inv_g
        if not _winds_up(pitch_unsat, tilt_max, err_fwd):
            self.forward_integral_m_s2 += kv_i * err_fwd * dt_s
        if not _winds_up(roll_unsat, tilt_max, -err_left):
            self.left_integral_m_s2 += kv_i * err_left * dt_s
        pitch_des = _clip(pitch_unsat, tilt_max)
        roll_des = _clip(roll_unsat, tilt_max)

        # Attitude P + rate D -> cyclic (nose down needs negative longitudinal cyclic).
        lon_unsat = self._lon_trim - ka_p * (pitch_des - pitch) + ka_d * q
        lat_unsat = self._lat_trim + ka_p * (roll_des - roll) - ka_d * p

        # Heading rate -> tail pitch (a faster left turn needs less tail pitch).
        heading_rate = (q * math.sin(roll) + r * math.cos(roll)) / math.cos(pitch)
        err_yaw = yaw_rate_c - heading_rate
        tail_unsat = self._tail_trim - kr_p * err_yaw - self.yaw_integral_rad
        if not _winds_up(tail_unsat, self._tail_limit, -err_yaw):
            self.yaw_integral_rad += kr_i * err_yaw * dt_s

        return np.array(
            (
                _clip(col_unsat, self._col_limit),
                _clip(lon_unsat, self._cyc_limit),
                _clip(lat_unsat, self._cyc_limit),
                _clip(tail_unsat, self._tail_limit),
                self._rotor_cmd,
            )
        )
