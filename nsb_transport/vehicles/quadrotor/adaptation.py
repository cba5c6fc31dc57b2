"""Adaptation stage of the quadrotor (paper Section VI-C, Fig. 4, for the second vehicle kind).

The velocity command v_c = [x', y', z', psi'] (ENU [m/s], heading rate [rad/s]) is rotated into
the heading frame (roll and pitch ignored, VI-C), then a cascade in the usual multirotor form
(PX4's structure; every gain here is this project's choice) produces the four motor commands:

* velocity PI (horizontal and vertical gains) -> desired acceleration -> thrust vector
  m a + the trim thrust vector (weight and the trim's cable load), its vertical part bounded by
  the thrust range, its horizontal part by the tilt limit and by what the range leaves;
* thrust direction -> desired roll and pitch; collective thrust = the vector's share along the
  measured body z axis;
* attitude P -> Euler-angle rates, with the commanded heading rate, -> body rates (Z-Y-X);
* body-rate PI -> angular acceleration -> torque (x inertia) around the trim torque;
* mixer: inverse allocation of the X500's rotors, roll/pitch before yaw before collective when a
  rotor saturates; rotor thrust -> rotor speed sqrt(T / k_f) -> normalised command.

Anti-windup: the velocity integrators stop when their output is limited and the error pushes
further (conditional integration, as the X-Cell's); the rate integrators are clamped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from nsb_transport.vehicles.adaptation import VehicleState
from nsb_transport.vehicles.quadrotor import adaptation_kernel as ak
from nsb_transport.vehicles.quadrotor.params import ROTOR_COUNT, ROTOR_TURNING_DIRECTION, QuadrotorParams
from nsb_transport.vehicles.quadrotor.trim import QuadrotorTrim, hover_trim


@dataclass(frozen=True)
class QuadrotorAdaptationParams:
    """Gains and limits of the quadrotor adaptation stage (SI units), for 500 Hz updates.

    Each loop is designed as if the inner ones were ideal; the bandwidths are spread by ~3x so
    that holds, the innermost staying below the motor lag (1/0.025 s = 40 rad/s).
    Velocity loops (desired acceleration = kp e + ki int e; PI on a pure integrator gives
    s^2 + kp s + ki: damping ratio kp / (2 sqrt(ki)), 1 with these gains):
      speed_kp_per_s 2.0, speed_ki_per_s2 1.0: horizontal [(m/s^2)/(m/s), (m/s^2)/m]; the
          integral absorbs drag, wind and a horizontal cable pull.
      climb_kp_per_s 4.0, climb_ki_per_s2 4.0: vertical; the integral absorbs a change of the
          cable load and the thrust loss of the rotors in axial flow.
      max_tilt_rad 35 deg (0.611): bound on the angle of the thrust vector from the vertical
          (PX4's MPC_TILTMAX_AIR is 45 deg; the X500 with a load has little thrust to spare).
    Attitude loop: attitude_kp_per_s 7.0, Euler-angle rate per angle error [1/s] (the roll and
        pitch loops follow a step with ~1/7 s; PX4's MC_ROLL_P default is 6.5).
    Body-rate loops (angular acceleration = kp e + ki int e, times the inertia):
      rate_kp_per_s 20.0, rate_ki_per_s2 20.0: roll and pitch [(rad/s^2)/(rad/s), (rad/s^2)/rad];
          bandwidth ~20 rad/s, half the slower motor pole; the integral (zero at 1 rad/s)
          absorbs moments the trim does not know (the cable joint's lever under a changing pull).
      yaw_rate_kp_per_s 5.0, yaw_rate_ki_per_s2 5.0: heading rate; the reaction torque is weak
          (0.016 m per N of thrust) so the loop is slower.
      rate_integral_limit_rad_s2 10.0: clamp on each rate integral [rad/s^2].
    """

    speed_kp_per_s: float = 2.0
    speed_ki_per_s2: float = 1.0
    climb_kp_per_s: float = 4.0
    climb_ki_per_s2: float = 4.0
    max_tilt_rad: float = math.radians(35.0)
    attitude_kp_per_s: float = 7.0
    rate_kp_per_s: float = 20.0
    rate_ki_per_s2: float = 20.0
    yaw_rate_kp_per_s: float = 5.0
    yaw_rate_ki_per_s2: float = 5.0
    rate_integral_limit_rad_s2: float = 10.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{f.name} must be a finite number >= 0, got {value!r}")
        if not 0.0 < self.max_tilt_rad < 0.5 * math.pi:
            raise ValueError(f"max_tilt_rad must lie in (0, pi/2) rad, got {self.max_tilt_rad!r}")


class QuadrotorCommand(NamedTuple):
    """What the last ``update`` decided, FLU body axes and the heading frame.

    motor_commands (4,): normalised commands sent [-]; rotor_thrusts_n (4,): the mixer's rotor
    thrusts [N] and collective_thrust_n their sum; roll_des_rad, pitch_des_rad: desired FLU
    attitude (pitch > 0 nose down) [rad]; body_rates_des_rad_s (3,) [rad/s]; torque_des_n_m (3,)
    asked of the mixer [N m]; saturated: the thrust vector or the mixer was limited.
    """

    motor_commands: tuple[float, float, float, float]
    rotor_thrusts_n: tuple[float, float, float, float]
    collective_thrust_n: float
    roll_des_rad: float
    pitch_des_rad: float
    body_rates_des_rad_s: tuple[float, float, float]
    torque_des_n_m: tuple[float, float, float]
    saturated: bool


def allocation_flu(params: QuadrotorParams) -> np.ndarray:
    """Allocation matrix (4, 4): rotor thrusts [N] -> [collective thrust N, FLU torque N m (3)]
    from the thrust lever arms and reaction torques (hover, no drag)."""
    positions = params.rotor_positions_frd_m
    x, y_flu = positions[:, 0], -positions[:, 1]
    # Thrust along +z_FLU at (x, y): moment (y T, -x T); a ccw rotor pushes the body cw (-z_FLU).
    yaw = -np.array(ROTOR_TURNING_DIRECTION) * params.moment_constant_m
    return np.vstack([np.ones(ROTOR_COUNT), y_flu, -x, yaw])


class QuadrotorAdaptation:
    """Quadrotor adaptation stage: ``update(v_c, state, dt_s)`` -> motor commands (4,) in [0, 1],
    the command vector of ``dynamics_kernel``.

    trim: feed-forward thrust vector and torque (default: the no-load hover trim of
    ``vehicle``); vehicle: the model parameters (mass, inertia, rotor geometry and limits).
    Implements ``vehicles.adaptation.VehicleAdapter``; the arithmetic lives in
    ``adaptation_kernel.update``, ``memory`` and ``constants`` are its arrays.
    """

    kind = "quadrotor"
    command_size = ROTOR_COUNT

    def __init__(
        self,
        params: QuadrotorAdaptationParams | None = None,
        trim: QuadrotorTrim | None = None,
        vehicle: QuadrotorParams | None = None,
    ) -> None:
        self.params = params or QuadrotorAdaptationParams()
        vehicle = vehicle or QuadrotorParams()
        trim = trim or hover_trim(vehicle)
        self.trim = trim
        p = self.params
        k = np.zeros(ak.CONSTANTS_SIZE)
        k[ak.K_SPEED_KP] = p.speed_kp_per_s
        k[ak.K_SPEED_KI] = p.speed_ki_per_s2
        k[ak.K_CLIMB_KP] = p.climb_kp_per_s
        k[ak.K_CLIMB_KI] = p.climb_ki_per_s2
        k[ak.K_TILT_MAX] = p.max_tilt_rad
        k[ak.K_ATT_KP] = p.attitude_kp_per_s
        k[ak.K_RATE_KP] = p.rate_kp_per_s
        k[ak.K_RATE_KI] = p.rate_ki_per_s2
        k[ak.K_YAW_RATE_KP] = p.yaw_rate_kp_per_s
        k[ak.K_YAW_RATE_KI] = p.yaw_rate_ki_per_s2
        k[ak.K_RATE_I_LIMIT] = p.rate_integral_limit_rad_s2
        k[ak.K_MASS] = vehicle.mass_kg
        k[ak.K_IXX], k[ak.K_IYY], k[ak.K_IZZ] = vehicle.inertia_kg_m2
        # Feed-forward from the trim's static rotor thrusts, so that at the trim state and a zero
        # command the stage returns the trim commands.
        allocation = allocation_flu(vehicle)
        trim_thrusts = vehicle.motor_constant_n_s2 * np.asarray(trim.rotor_speeds_rad_s) ** 2
        wrench = allocation @ trim_thrusts
        roll, pitch = trim.roll_rad, -trim.pitch_rad  # FRD pitch -> FLU pitch
        direction = [math.cos(roll) * math.sin(pitch), -math.sin(roll), math.cos(roll) * math.cos(pitch)]
        k[ak.K_TRIM_FORCE : ak.K_TRIM_FORCE + 3] = wrench[0] * np.array(direction)
        k[ak.K_TRIM_TORQUE : ak.K_TRIM_TORQUE + 3] = wrench[1:]
        k[ak.K_ROTOR_THRUST_MIN] = vehicle.idle_rotor_thrust_n
        k[ak.K_ROTOR_THRUST_MAX] = vehicle.max_rotor_thrust_n
        k[ak.K_MOTOR_CONSTANT] = vehicle.motor_constant_n_s2
        k[ak.K_IDLE_SPEED] = vehicle.idle_rotor_speed_rad_s
        k[ak.K_MAX_SPEED] = vehicle.max_rotor_speed_rad_s
        k[ak.K_MIX : ak.K_MIX + 16] = np.linalg.inv(allocation).ravel()
        self.constants = k
        self.memory = np.zeros(ak.MEMORY_SIZE)

    def reset(self, state: VehicleState | None) -> None:
        """Zero the integrators and the record (the stage reads no history from ``state``)."""
        del state  # the interface passes it; nothing here depends on the previous sample
        self.memory[:] = 0.0

    @property
    def last_command(self) -> QuadrotorCommand:
        """Record of the last ``update`` (zeros before the first)."""
        m = self.memory
        thrusts = m[ak.M_ROTOR_THRUST : ak.M_ROTOR_THRUST + ROTOR_COUNT]
        return QuadrotorCommand(
            motor_commands=tuple(m[ak.M_MOTOR_CMD : ak.M_MOTOR_CMD + ROTOR_COUNT].tolist()),
            rotor_thrusts_n=tuple(thrusts.tolist()),
            collective_thrust_n=float(m[ak.M_THRUST_N]),
            roll_des_rad=float(m[ak.M_ROLL_DES]),
            pitch_des_rad=float(m[ak.M_PITCH_DES]),
            body_rates_des_rad_s=tuple(m[ak.M_RATES_DES : ak.M_RATES_DES + 3].tolist()),
            torque_des_n_m=tuple(m[ak.M_TORQUE_DES : ak.M_TORQUE_DES + 3].tolist()),
            saturated=bool(m[ak.M_SATURATED]),
        )

    def update(self, v_c: np.ndarray, state: VehicleState, dt_s: float) -> np.ndarray:
        """Velocity command v_c (4,) [m/s, ENU; rad/s] and measured state -> motor commands (4,)
        in [0, 1]; dt_s > 0 [s] is the time since the last call."""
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
