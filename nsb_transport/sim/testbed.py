"""The physics testbed of the paper's Section VI: n vehicles (X-Cell helicopters, quadrotors,
any mix: ``vehicles.registry``) carrying one payload on flexible cables, in wind, over the
ground, among obstacles, each with a gimbaled 3D LiDAR.

Everything the testbed exposes is in the ENU world frame (FLU body axes); the vehicle models
keep their own NED/FRD axes inside (``nsb_transport.frames`` converts at the boundary).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import ModuleType

import numpy as np

from nsb_transport.cables.cable import CableSystem
from nsb_transport.cables.cable_params import CableSystemParams
from nsb_transport.frames import euler_flu_enu
from nsb_transport.sensors.lidar import Lidar, LidarParams, LidarScan
from nsb_transport.sim import testbed_kernel as tk
from nsb_transport.sim.fused import fused_loop, kernel_array, kinds_in_order
from nsb_transport.vehicles import rigid_body_kernel as rb
from nsb_transport.vehicles.adaptation import VehicleState
from nsb_transport.vehicles.fleet import Vehicle
from nsb_transport.vehicles.kind import VehicleKind
from nsb_transport.vehicles.registry import vehicle_kind
from nsb_transport.wind import NoWind, WindModel, sample_wind
from nsb_transport.world.obstacles import World

# Physics steps of wind sampled at once (``Testbed._winds``): 1 s at the default 1 ms step.
WIND_BLOCK_STEPS = 1000


class SimulationDivergedError(RuntimeError):
    """The simulation reached a non-finite or runaway state; ``vehicle`` (1-based, or None for
    the payload), ``quantity`` and ``time_s`` say where and when."""

    def __init__(self, message: str, vehicle: int | None, quantity: str, time_s: float) -> None:
        super().__init__(message)
        self.vehicle = vehicle
        self.quantity = quantity
        self.time_s = time_s


@dataclass(frozen=True)
class TestbedParams:
    """Integration and safety settings of the testbed.

    physics_step_s: outer fixed step [s]; 0.001 (paper VI-C: RK4 at 1 ms for the vehicles).
    cable_substeps: velocity-Verlet sub-steps of the cables per outer step; 0 picks the stable
        count of ``CableSystemParams.stable_substeps`` (4 for Table I at 1 ms; RK4 at 1 ms is
        unstable for that cable, paper-notes.md).
    max_body_speed_m_s: a vehicle faster than this [m/s] stops the run (runaway).
    max_body_rate_rad_s: a vehicle turning faster than this [rad/s] stops the run; the
        X-Cell's full-cyclic roll rate is ~3.4 rad/s.
    rotor_speed_range_rad_s: (min, max) X-Cell main-rotor speed [rad/s] outside which the run stops
        (nominal 167 rad/s; a quadrotor's motor model bounds its rotor speeds itself).
    max_link_stretch: a cable link longer than this many rest lengths stops the run.
    """

    __test__ = False  # not a pytest test class despite its name

    physics_step_s: float = 0.001
    cable_substeps: int = 0
    max_body_speed_m_s: float = 60.0
    max_body_rate_rad_s: float = 30.0
    rotor_speed_range_rad_s: tuple[float, float] = (60.0, 300.0)
    max_link_stretch: float = 3.0

    def __post_init__(self) -> None:
        if not (0.0 < self.physics_step_s <= 0.01):
            raise ValueError(f"physics_step_s must be in (0, 0.01] s, got {self.physics_step_s!r}")
        if not (isinstance(self.cable_substeps, int) and self.cable_substeps >= 0):
            raise ValueError(f"cable_substeps must be an integer >= 0, got {self.cable_substeps!r}")
        lo, hi = self.rotor_speed_range_rad_s
        if not 0.0 <= lo < hi:
            raise ValueError(f"rotor_speed_range_rad_s must be (min, max) with 0 <= min < max, got {lo, hi}")
        if self.max_body_speed_m_s <= 0.0 or self.max_body_rate_rad_s <= 0.0 or self.max_link_stretch <= 1.0:
            raise ValueError("max_body_speed_m_s and max_body_rate_rad_s must be > 0, max_link_stretch > 1")

    def limits(self, ground_height_m: float) -> np.ndarray:
        """The health limits as the kernel reads them, with the world's ground height [m]."""
        lo, hi = self.rotor_speed_range_rad_s
        return np.array(
            [
                self.max_body_speed_m_s,
                self.max_body_rate_rad_s,
                lo,
                hi,
                self.max_link_stretch,
                ground_height_m,
            ]
        )


_HEALTH_QUANTITY = {
    tk.HEALTH_VEHICLE_NOT_FINITE: ("state", "its state is not finite"),
    tk.HEALTH_VEHICLE_SPEED: ("body speed", "its speed exceeds {speed} m/s"),
    tk.HEALTH_VEHICLE_RATE: ("angular rate", "it is spinning faster than {rate} rad/s"),
    tk.HEALTH_ROTOR_SPEED: ("rotor speed", "its rotor speed left {rotor} rad/s"),
    tk.HEALTH_CABLE_NOT_FINITE: ("cable state", "its cable state is not finite"),
    tk.HEALTH_CABLE_STRETCH: (
        "cable stretch",
        "a link of its cable is stretched beyond {stretch} rest lengths",
    ),
    tk.HEALTH_PAYLOAD_NOT_FINITE: ("payload state", "the payload state is not finite"),
    tk.HEALTH_VEHICLE_GROUND: ("height", "its centre of gravity went below the ground"),
}


class FleetLayout:
    """How a fleet sits in the fused loop: its kinds in registry order (``kinds``), each
    vehicle's index among them (``kind_index``), one kernel parameter set per kind
    (``kernel_params``, and as the loop takes them, flat: ``kernel_arrays``), the row widths of
    states and commands and the joint offsets [m]."""

    def __init__(self, vehicles: tuple[Vehicle, ...]) -> None:
        self.vehicles = vehicles
        self.n_vehicles = len(vehicles)
        self.kinds = kinds_in_order([v.kind for v in vehicles])
        self.kind_index = np.array([self.kinds.index(v.kind) for v in vehicles], dtype=np.int64)
        params = []
        for name in self.kinds:
            sets = {v.params for v in vehicles if v.kind == name}
            if len(sets) != 1:
                raise ValueError(f"the {name} vehicles of a fleet share one parameter set, got {len(sets)}")
            params.append(vehicle_kind(name).kernel_params(sets.pop()))
        self.kernel_params = tuple(params)
        self.kernel_arrays = tuple(kernel_array(p) for p in params)
        self.state_width = max(v.spec.state_size for v in vehicles) if vehicles else 0
        self.command_width = max(v.spec.command_size for v in vehicles) if vehicles else 0
        self.joint_offsets_m = np.array([v.spec.joint_offset_m(v.params) for v in vehicles])
        self.loop: ModuleType = fused_loop(self.kinds)

    def by_kind(
        self, mapping: Callable[[VehicleKind, np.ndarray], np.ndarray], rows: np.ndarray, width: int
    ) -> np.ndarray:
        """(n, width): ``mapping(kind, its vehicles' rows)`` for each kind of the fleet, one call
        a kind (a fleet of one kind: one call for all)."""
        if len(self.kinds) == 1:
            return mapping(vehicle_kind(self.kinds[0]), rows)
        out = np.empty((self.n_vehicles, width))
        for j, name in enumerate(self.kinds):
            mine = self.kind_index == j
            out[mine] = mapping(vehicle_kind(name), rows[mine])
        return out

    def joint_positions_enu(self, states: np.ndarray) -> np.ndarray:
        """Cable-joint positions (n, 3) [m, ENU] of the fleet's ``states``."""
        out = np.empty((self.n_vehicles, 3))
        self.loop.joint_positions_enu(states, self.kind_index, *self.kernel_arrays, out)
        return out


@dataclass
class Testbed:
    """n vehicles, optionally carrying the payload, advanced in fixed steps.

    Build it with ``Testbed.hovering`` (every vehicle at hover trim, the payload hanging at rest
    in static equilibrium) or from explicit states. ``vehicles``: the fleet, any mix of kinds
    (``vehicles.registry``; default n X-Cells), one parameter set per kind; ``states`` (n, S)
    and ``servo_cmd`` (n, C): each row its vehicle's kernel state (NED/FRD) and actuator
    commands, S and C the fleet's longest kind's, a row zero past its own kind's length. ``step``
    advances the physics holding the commands (the fused loop of the fleet's kinds,
    ``sim.fused``); LiDAR scans are taken at their rate and kept in ``latest_scans``.
    """

    __test__ = False

    states: np.ndarray
    cables: CableSystem | None
    vehicles: tuple[Vehicle, ...] = ()
    world: World = field(default_factory=World)
    lidar: LidarParams | None = field(default_factory=LidarParams)
    wind: WindModel = field(default_factory=NoWind)
    params: TestbedParams = field(default_factory=TestbedParams)
    time_s: float = 0.0
    # (n, C), held between steps; None: zeros, set by __post_init__ (never None after it)
    servo_cmd: np.ndarray = field(default=None)  # type: ignore[arg-type]
    latest_scans: list[LidarScan] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.states = np.ascontiguousarray(self.states, dtype=float)
        n = self.states.shape[0] if self.states.ndim == 2 else 0
        self.vehicles = tuple(self.vehicles) or tuple(Vehicle() for _ in range(n))
        if n < 1 or len(self.vehicles) != n:
            raise ValueError(
                f"states must be (n >= 1, S) for {len(self.vehicles)} vehicles, got {self.states.shape}"
            )
        fleet = FleetLayout(self.vehicles)
        if self.states.shape[1] != fleet.state_width:
            raise ValueError(
                f"states must be (n, {fleet.state_width}) for this fleet, got {self.states.shape}"
            )
        if self.cables is not None and self.cables.n_cables != n:
            raise ValueError(f"{self.cables.n_cables} cables for {n} vehicles: need one cable per vehicle")
        if self.servo_cmd is None:
            self.servo_cmd = np.zeros((n, fleet.command_width))
        self.servo_cmd = np.array(self.servo_cmd, dtype=float).reshape(n, fleet.command_width)
        self.fleet = fleet
        self._limits = self.params.limits(self.world.ground_height_m)
        dt = self.params.physics_step_s
        if self.cables is not None:
            self._cable_p = kernel_array(self.cables.params.kernel())
            self._substeps = self.params.cable_substeps or self.cables.substeps_for(dt)
            self._rest_length_m = self.cables.params.cable.rest_length_m
            self.cable_force_enu = self.cables.cable_force_n  # shared: the kernel updates both
        else:
            # No cable: empty mass arrays make the kernel skip the cable stage.
            self._cable_p = kernel_array(CableSystemParams().kernel())
            self._substeps = 1
            self._rest_length_m = 1.0
            self.cable_force_enu = np.zeros((n, 3))
            self._no_mass = np.zeros((n, 0, 3))
            self._no_payload = np.zeros(3)
        self._lidar = Lidar(self.lidar) if self.lidar is not None else None
        self._next_scan_s = self.time_s
        # Time is kept as a whole number of steps (no drift); a non-zero start time counts too.
        self._step_count = round(self.time_s / dt)
        self._obs = np.zeros((n, rb.OBS_SIZE))
        self._obs_step = -1
        self._wind_model: WindModel | None = None  # the model self._wind_block was sampled from
        self._wind_block = np.zeros((0, 3))
        self._wind_first_step = 0

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def hovering(
        cls,
        vehicle_pos_enu: np.ndarray,
        vehicle_yaw_enu_rad: np.ndarray | None = None,
        *,
        vehicles: Sequence[Vehicle] | None = None,
        cables: CableSystemParams | None = None,
        carry_payload: bool = True,
        world: World | None = None,
        lidar: LidarParams | None = None,
        wind: WindModel | None = None,
        params: TestbedParams | None = None,
        trim_iterations: int = 3,
    ) -> Testbed:
        """Vehicles (default X-Cells) with their c.g. at ``vehicle_pos_enu`` (n, 3) [m, ENU] and
        headings ``vehicle_yaw_enu_rad`` (n,) [rad], each at hover trim; with ``carry_payload``
        the payload hangs in static equilibrium under their joints and every trim includes its
        cable force. The trim and the equilibrium depend on each other (the joint moves with the
        trim attitude), so they are iterated ``trim_iterations`` times."""
        pos = np.asarray(vehicle_pos_enu, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 1 or not np.all(np.isfinite(pos)):
            raise ValueError(f"vehicle_pos_enu must be finite with shape (n >= 1, 3), got {pos.shape}")
        n = pos.shape[0]
        yaw = np.zeros(n) if vehicle_yaw_enu_rad is None else np.asarray(vehicle_yaw_enu_rad, dtype=float)
        if yaw.shape != (n,):
            raise ValueError(f"vehicle_yaw_enu_rad must have shape ({n},), got {yaw.shape}")
        fleet = FleetLayout(tuple(vehicles) if vehicles is not None else tuple(Vehicle() for _ in range(n)))
        if fleet.n_vehicles != n:
            raise ValueError(f"{fleet.n_vehicles} vehicles for {n} positions: need one each")
        cable_params = cables or CableSystemParams()
        load_enu = np.zeros((n, 3))
        states = np.zeros((n, fleet.state_width))
        cmds = np.zeros((n, fleet.command_width))
        system = None
        for _ in range(max(1, trim_iterations) if carry_payload else 1):
            for i, vehicle in enumerate(fleet.vehicles):
                kind = vehicle.spec
                state, cmd = kind.hover(vehicle.params, pos[i], float(yaw[i]), load_enu[i])
                states[i, : kind.state_size] = state
                cmds[i, : kind.command_size] = cmd
            if carry_payload:
                system = CableSystem.hanging(
                    fleet.joint_positions_enu(states),
                    cable_params.cable,
                    cable_params.payload,
                    cable_params.env,
                )
                load_enu = system.cable_force_n.copy()
        return cls(
            states=states,
            cables=system,
            vehicles=fleet.vehicles,
            world=world or World(),
            lidar=lidar,
            wind=wind or NoWind(),
            params=params or TestbedParams(),
            servo_cmd=cmds,
        )

    # -- stepping -----------------------------------------------------------------------------

    @property
    def n_vehicles(self) -> int:
        """Number of vehicles."""
        return self.states.shape[0]

    def step(self, servo_cmd: np.ndarray | None = None, n_steps: int = 1) -> None:
        """Advance ``n_steps`` physics steps holding ``servo_cmd`` (n, C) (default: the last
        ones). Raises SimulationDivergedError on a non-finite or runaway state, naming the vehicle."""
        if servo_cmd is not None:
            cmd = np.asarray(servo_cmd, dtype=float)
            if cmd.shape != self.servo_cmd.shape or not np.all(np.isfinite(cmd)):
                raise ValueError(
                    f"servo_cmd must be finite with shape {self.servo_cmd.shape}, got {cmd.shape}"
                )
            self.servo_cmd[:] = cmd
        f = self.fleet
        code, index, done = f.loop.advance(
            self.states, f.kind_index, self.servo_cmd, self._winds(n_steps), self.cable_force_enu,
            *self._cable_arrays(), *f.kernel_arrays, self._cable_p, self.params.physics_step_s,
            self._substeps, self._limits, self._rest_length_m,
        )  # fmt: skip
        self._finish_steps(code, index, done)

    def step_adapted(
        self,
        v_c: np.ndarray,
        adapt_memory: np.ndarray,
        adapt_constants: np.ndarray,
        n_ticks: int,
        steps_per_tick: int,
    ) -> None:
        """Advance ``n_ticks`` adaptation periods of ``steps_per_tick`` physics steps with each
        vehicle's adaptation kernel in the loop (its kind's ``loop_kernel.adaptation_update``):
        v_c (n, 4) held, memory (n, .) updated in place, constants (n, .), each row as long as
        the fleet's longest kind's. The last commands are left in ``servo_cmd``."""
        f = self.fleet
        code, index, done = f.loop.advance_adapted(
            self.states, f.kind_index, v_c, adapt_memory, adapt_constants, steps_per_tick,
            self._winds(n_ticks * steps_per_tick), self.cable_force_enu, *self._cable_arrays(),
            *f.kernel_arrays, self._cable_p, self.params.physics_step_s, self._substeps, self._limits,
            self._rest_length_m, self.servo_cmd,
        )  # fmt: skip
        self._finish_steps(code, index, done)

    def _winds(self, n_steps: int) -> np.ndarray:
        """Air velocities (n_steps, 3) [m/s, ENU] at the next n_steps step times, sliced from a
        block sampled WIND_BLOCK_STEPS at a time (a wind model is a function of time: the same
        values as sampled per call, at a few numpy calls per block instead of per call)."""
        first = self._step_count - self._wind_first_step
        if self._wind_model is not self.wind or first < 0 or first + n_steps > len(self._wind_block):
            count = max(n_steps, WIND_BLOCK_STEPS)
            times = (self._step_count + np.arange(count)) * self.params.physics_step_s
            self._wind_block = np.ascontiguousarray(sample_wind(self.wind, times), dtype=float)
            self._wind_model, self._wind_first_step, first = self.wind, self._step_count, 0
        return self._wind_block[first : first + n_steps]

    def _cable_arrays(self) -> tuple:
        if self.cables is not None:
            c = self.cables
            return c.mass_pos_enu, c.mass_vel_enu, c.payload_pos_enu, c.payload_vel_enu
        return self._no_mass, self._no_mass, self._no_payload, self._no_payload

    def _finish_steps(self, code: int, index: int, done: int) -> None:
        self._step_count += done
        self.time_s = self._step_count * self.params.physics_step_s
        if code != tk.HEALTH_OK:
            self._raise_diverged(code, index)
        if self._lidar is not None and self.time_s + 1e-12 >= self._next_scan_s:
            self.latest_scans = self.scan()
            self._next_scan_s += self._lidar.period_s

    @property
    def next_scan_s(self) -> float:
        """Time [s] of the next LiDAR scan (inf without LiDAR)."""
        return self._next_scan_s if self._lidar is not None else math.inf

    def _raise_diverged(self, code: int, index: int) -> None:
        quantity, what = _HEALTH_QUANTITY[code]
        lo, hi = self.params.rotor_speed_range_rad_s
        what = what.format(
            speed=self.params.max_body_speed_m_s,
            rate=self.params.max_body_rate_rad_s,
            rotor=f"[{lo}, {hi}]",
            stretch=self.params.max_link_stretch,
        )
        vehicle = None if code == tk.HEALTH_PAYLOAD_NOT_FINITE else index + 1
        who = "the payload" if vehicle is None else f"vehicle {vehicle}"
        raise SimulationDivergedError(
            f"simulation stopped at t = {self.time_s:.3f} s: {who}: {what}", vehicle, quantity, self.time_s
        )

    # -- sensors ------------------------------------------------------------------------------

    def scan(self) -> list[LidarScan]:
        """One LiDAR scan per vehicle at the current state (stamped with the current time)."""
        if self._lidar is None:
            return []
        pos = self.position_enu()
        yaw = self.yaw_enu()
        payload = self.payload_position_enu()
        edge = self.cables.params.payload.edge_m if self.cables is not None else 0.0
        scans = []
        for i in range(self.n_vehicles):
            others = np.delete(pos, i, axis=0)
            scans.append(
                self._lidar.scan(
                    pos[i], float(yaw[i]), self.world, others, payload, edge, stamp_s=self.time_s
                )
            )
        return scans

    # -- state in the world frame -------------------------------------------------------------

    def _observation(self) -> np.ndarray:
        """(n, OBS_SIZE) world-frame view of the vehicle states, computed once per step."""
        if self._obs_step != self._step_count:
            self.fleet.loop.observe(self.states, self.fleet.kind_index, self._obs, self.fleet.joint_offsets_m)
            self._obs_step = self._step_count
        return self._obs

    def position_enu(self) -> np.ndarray:
        """Helicopter c.g. positions (n, 3) [m, ENU]."""
        return self._observation()[:, rb.OBS_POS : rb.OBS_POS + 3].copy()

    def velocity_enu(self) -> np.ndarray:
        """Helicopter c.g. velocities (n, 3) [m/s, ENU]."""
        return self._observation()[:, rb.OBS_VEL : rb.OBS_VEL + 3].copy()

    def attitude_enu(self) -> np.ndarray:
        """Attitudes (n, 4) as scalar-first quaternions FLU body -> ENU."""
        return self._observation()[:, rb.OBS_QUAT_ENU : rb.OBS_QUAT_ENU + 4].copy()

    def euler_ned(self) -> np.ndarray:
        """Roll, pitch, yaw (n, 3) [rad] in the model's NED/FRD convention."""
        return self._observation()[:, rb.OBS_EULER_NED : rb.OBS_EULER_NED + 3].copy()

    def euler_flu_enu(self) -> np.ndarray:
        """Roll, pitch, yaw (n, 3) [rad] of the FLU bodies in ENU (``frames.euler_flu_enu``):
        what the adaptation stages read and the state messages carry."""
        obs = self._observation()
        return euler_flu_enu(obs[:, rb.OBS_EULER_NED : rb.OBS_EULER_NED + 3], obs[:, rb.OBS_YAW_ENU])

    def yaw_enu(self) -> np.ndarray:
        """Headings (n,) [rad] from +x (east), counter-clockwise."""
        return self._observation()[:, rb.OBS_YAW_ENU].copy()

    def body_rates_flu(self) -> np.ndarray:
        """Body angular rates (n, 3) [rad/s] in FLU axes."""
        return self._observation()[:, rb.OBS_RATES_FLU : rb.OBS_RATES_FLU + 3].copy()

    def rotor_speed_rad_s(self) -> np.ndarray:
        """Rotor speeds (n,) [rad/s]: an X-Cell's main rotor, a multirotor's mean."""
        return self._observation()[:, rb.OBS_ROTOR].copy()

    def flapping_rad(self) -> np.ndarray:
        """Rotor flapping a1, b1 (n, 2) [rad] (zeros for kinds whose rotors do not flap)."""
        return self.fleet.by_kind(lambda kind, rows: kind.flapping_rad(rows), self.states, 2)

    def joint_position_enu(self) -> np.ndarray:
        """Positions (n, 3) [m, ENU] of the spherical joints the cables hang from."""
        return self._observation()[:, rb.OBS_JOINT_ENU : rb.OBS_JOINT_ENU + 3].copy()

    def payload_position_enu(self) -> np.ndarray | None:
        """Payload position (3,) [m, ENU], or None without payload."""
        return None if self.cables is None else self.cables.payload_pos_enu.copy()

    def payload_velocity_enu(self) -> np.ndarray | None:
        """Payload velocity (3,) [m/s, ENU], or None without payload."""
        return None if self.cables is None else self.cables.payload_vel_enu.copy()

    def cable_force_norm_n(self) -> np.ndarray:
        """Norms f_i (n,) [N] of the cable-force readings F_i."""
        force = self.cable_force_enu
        return np.sqrt((force * force).sum(axis=1))  # np.linalg.norm's arithmetic, less overhead

    def wind_enu(self) -> np.ndarray:
        """Air velocity (3,) [m/s, ENU] at the current time."""
        return self.wind.velocity_enu(self.time_s)

    def total_mass_kg(self) -> float:
        """Payload plus all cable masses [kg] (zero without payload)."""
        if self.cables is None:
            return 0.0
        p = self.cables.params
        return p.payload.mass_kg + self.n_vehicles * p.cable.mass_kg


def max_link_stretch(testbed: Testbed) -> float:
    """Largest link length over rest length among all cables (1.0 = unstretched)."""
    if testbed.cables is None:
        return math.nan
    c = testbed.cables
    joints = testbed.joint_position_enu()[:, None, :]
    payload = np.broadcast_to(c.payload_pos_enu, (testbed.n_vehicles, 1, 3))
    chain = np.concatenate((joints, c.mass_pos_enu, payload), axis=1)
    lengths = np.linalg.norm(np.diff(chain, axis=1), axis=2)
    return float(lengths.max() / c.params.cable.rest_length_m)


def vehicle_states(testbed: Testbed) -> list[VehicleState]:
    """One ``VehicleState`` per vehicle of the testbed, from its world-frame accessors."""
    pos = testbed.position_enu().tolist()
    vel = testbed.velocity_enu().tolist()
    euler = testbed.euler_flu_enu().tolist()
    rates = testbed.body_rates_flu().tolist()
    rotor = testbed.rotor_speed_rad_s().tolist()
    return [
        VehicleState(
            position_m=tuple(pos[i]),
            velocity_m_s=tuple(vel[i]),
            roll_rad=euler[i][0],
            pitch_rad=euler[i][1],
            yaw_rad=euler[i][2],
            body_rates_rad_s=tuple(rates[i]),
            rotor_speed_rad_s=rotor[i],
        )
        for i in range(testbed.n_vehicles)
    ]
