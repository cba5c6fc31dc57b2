"""The multi-rate loop of a run (the paper's Fig. 4): one engine for the embedded runner and for
the node graph's simulator, so both compute, sample and end a run alike.

Time advances in adaptation periods of ``steps`` physics steps (2 ms: 500 Hz adaptation, 1 kHz
physics); period k starts at t_k, the testbed's own time arithmetic. At each period start:

- the controller is due at the first period start at or after j / controller_hz (``Schedule``;
  its period alternates between 16 and 18 ms at 60 Hz), on the state at t_k and the LiDAR scans
  taken since its previous run; its filtered cable-force norms (the moving average of (7)) are
  kept for the recording (``filtered_force_n``);
- each recording stream (states, viewer copies, markers: ``RecordRates``) is due at the first
  period start (or the run's end) at or after its own multiples of 1 / rate, and describes the
  state at that time; new
  scans are recorded at most at ``record.scans_hz``; a state sample is also the metrics' physics
  sample;
- the adaptation stage turns the newest v_c and each vehicle's state into servo commands that
  the physics holds over the period.

The run ends at its duration, or one period after a controller update that ``end_when`` accepts
(the payload at an open path's end: ``at_path_end``; that update's commands act for one period).

Embedded (``run``): the controller runs in-process, and with each vehicle's own kind's adapter
(``vehicles.kind.FusedAdapter``) the adaptation stage runs inside the physics kernel
(``Testbed.step_adapted``), one call up to the next period where
something is due: the same arithmetic as one call per period. Node graph (``begin_period``,
``end_period``): the simulator publishes what the ``Period`` says is due, the controller and the
adaptation stages answer from their processes, and their servo commands step the physics.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from nsb_transport.analysis.metrics import RunMetrics
from nsb_transport.control.controller import ControllerStatus, NsbController
from nsb_transport.control.objectives import END_OF_PATH_TOLERANCE_M, MovingAverage
from nsb_transport.scenario.schema import RecordRates
from nsb_transport.sensors.lidar import LidarScan
from nsb_transport.sim.closed_loop import TIME_TOLERANCE_S, LoopRates, ticks_until
from nsb_transport.sim.testbed import Testbed, vehicle_states
from nsb_transport.vehicles.adaptation import VehicleAdapter
from nsb_transport.vehicles.kind import FusedAdapter

# Velocity commands from somewhere other than the NSB controller (tests, manual flight):
# (time [s], testbed) -> v_c (n, 4) [m/s, m/s, m/s, rad/s].
VelocitySource = Callable[[float, Testbed], np.ndarray]


def reached_path_end(path_length_m: float, s_m: float, path_error_m: float) -> bool:
    """The payload has arrived at an open path's end: its closest point s(t) [m] within
    END_OF_PATH_TOLERANCE_M of the length and its path error [m] within it too. s alone ended
    runs with the payload blown 1.5 m off the end by a gust that came as it arrived."""
    return path_length_m - s_m < END_OF_PATH_TOLERANCE_M and path_error_m < END_OF_PATH_TOLERANCE_M


class Schedule:
    """Something due every ``period_s`` [s] of sim time from ``start_s``: at the first time
    t >= next - TIME_TOLERANCE_S, next then advancing by one period (no drift). Controller
    ticks and recording samples alike; ask once per period start, in order."""

    def __init__(self, period_s: float, start_s: float = 0.0) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be a finite number > 0 [s], got {period_s!r}")
        self.period_s = period_s
        self.next_s = start_s

    def due(self, t_s: float) -> bool:
        """Whether it is due at ``t_s`` [s]; advances if so."""
        if t_s >= self.next_s - TIME_TOLERANCE_S:
            self.next_s += self.period_s
            return True
        return False


@dataclass(slots=True)
class Period:
    """What is due at the start of one adaptation period (index, time [s]). ``scans``: the LiDAR
    scans taken since the previous period (None if none), ``record_scans`` whether the recording
    takes them. Embedded runs also carry the controller's update of this period (``status``,
    None when it did not run) and the v_c (n, 4) it gave."""

    index: int
    time_s: float
    controller_due: bool
    scans: list[LidarScan] | None
    record_scans: bool
    state_sample: bool
    viewer_sample: bool
    marker_sample: bool
    status: ControllerStatus | None = None
    v_c: np.ndarray | None = None


class CompactStates(NamedTuple):
    """The fleet's state as recorded and sent (``VehicleState`` messages): ENU position [m] and
    velocity [m/s], attitude quaternion (w, x, y, z) body FLU to ENU, FLU body rates [rad/s],
    rotor speed [rad/s], flapping a1, b1 [rad] and Euler angles (roll, pitch, yaw) [rad] with FLU
    pitch and ENU yaw; arrays with one row per vehicle."""

    position: np.ndarray
    velocity: np.ndarray
    attitude: np.ndarray
    body_rates: np.ndarray
    rotor_speed: np.ndarray
    flap_a1: np.ndarray
    flap_b1: np.ndarray
    euler: np.ndarray


class LoopEngine:
    """Testbed + adapters + (NSB controller or another velocity source) on one schedule.

    ``record``: the recording rates (defaults without one); ``path_length_m``: the length of the
    open path whose end ends the run (``at_path_end``), None if the path's end does not;
    ``metrics``, when set, gets every physics sample (and, in ``run``, every controller update).
    """

    def __init__(
        self,
        testbed: Testbed,
        adapters: Sequence[VehicleAdapter],
        controller: NsbController | None = None,
        velocity_source: VelocitySource | None = None,
        rates: LoopRates | None = None,
        record: RecordRates | None = None,
        path_length_m: float | None = None,
    ) -> None:
        if (controller is None) == (velocity_source is None):
            raise ValueError("LoopEngine needs exactly one of controller and velocity_source")
        if len(adapters) != testbed.n_vehicles:
            raise ValueError(f"{len(adapters)} adapters for {testbed.n_vehicles} vehicles: need one each")
        self.testbed = testbed
        self.adapters = list(adapters)
        self.controller = controller
        self.velocity_source = velocity_source
        self.rates = rates or LoopRates()
        self.record = record or RecordRates()
        self.path_length_m = path_length_m
        self.metrics: RunMetrics | None = None
        self.steps = self.rates.physics_steps_per_adaptation(testbed.params.physics_step_s)
        self._adapt_dt = self.steps * testbed.params.physics_step_s
        n = testbed.n_vehicles
        self.v_c = np.zeros((n, 4))
        self.status: ControllerStatus | None = None
        # The controller's low-pass of the cable-force norms, fed the norms it reads at its ticks:
        # the recorded filtered value also where the controller runs in another process.
        window = controller.params.force_filter_window if controller is not None else 1
        self._force_filter = MovingAverage(n, window)
        self.filtered_force_n = testbed.cable_force_norm_n()
        self.index = round(testbed.time_s / self._adapt_dt)
        for adapter, state in zip(self.adapters, vehicle_states(testbed), strict=True):
            adapter.reset(state)
        self.start(math.inf)

    @property
    def adaptation_period_s(self) -> float:
        """Time between adaptation ticks [s] (2 ms at the paper's rates)."""
        return self._adapt_dt

    # -- the per-period API ------------------------------------------------------------------

    def start(self, duration_s: float, sample_period_s: float | None = None) -> None:
        """Schedules from the testbed's present time for ``duration_s`` [s]; ``sample_period_s``
        [s] samples the states at that period instead of ``record.states_hz``."""
        t = self.testbed.time_s
        rec = self.record
        self._end_s = t + duration_s - TIME_TOLERANCE_S
        self._ending = False
        self._controller_due = Schedule(1.0 / self.rates.controller_hz, t)
        self._state_due = Schedule(sample_period_s or 1.0 / rec.states_hz, t)
        self._viewer_due = Schedule(1.0 / rec.viewer_hz, t)
        self._marker_due = Schedule(1.0 / rec.markers_hz, t)
        self._scan_period_s = 1.0 / rec.scans_hz
        self._next_record_scan_s = t
        self._scan_stamp_s = -math.inf  # newest scan seen at a period start
        self._controller_scan_s = -math.inf  # newest scan the controller has had

    def begin_period(self) -> Period | None:
        """What is due at the present period start (schedules advanced), None once the run is
        over. Feeds the force filter at controller ticks and the metrics at state samples."""
        tb = self.testbed
        if self._ending or tb.time_s >= self._end_s:
            return None
        controller_due = self._controller_due.due(tb.time_s)
        if controller_due:
            self.filtered_force_n = self._force_filter.update(tb.cable_force_norm_n())
        return self._period(controller_due)

    def end_sample(self) -> Period | None:
        """The samples due at the end of the run, after its last period (no controller, no
        adaptation: the state the run ended in), None if none is; once, after the last period."""
        period = self._period(False)
        if period.state_sample or period.viewer_sample or period.marker_sample or period.record_scans:
            return period
        return None

    def _period(self, controller_due: bool) -> Period:
        tb = self.testbed
        t = tb.time_s
        scans = tb.latest_scans or None
        if scans is not None and scans[0].stamp_s > self._scan_stamp_s:
            self._scan_stamp_s = scans[0].stamp_s
        else:
            scans = None
        record_scans = scans is not None and t >= self._next_record_scan_s - TIME_TOLERANCE_S
        if record_scans:
            self._next_record_scan_s = t + self._scan_period_s
        period = Period(
            self.index,
            t,
            controller_due,
            scans,
            record_scans,
            self._state_due.due(t),
            self._viewer_due.due(t),
            self._marker_due.due(t),
        )
        if period.state_sample and self.metrics is not None:
            cables = tb.cables.mass_pos_enu if tb.cables is not None else None
            self.metrics.on_physics(
                t, tb.position_enu(), cables, tb.payload_position_enu(), tb.cable_force_norm_n()
            )
        return period

    def end_period(self, servo_cmd: np.ndarray) -> None:
        """The physics of the present period with ``servo_cmd`` (n, command size) held."""
        self.testbed.step(servo_cmd, n_steps=self.steps)
        self.index += 1

    def end_after_period(self) -> None:
        """End the run once the present period has been stepped."""
        self._ending = True

    def at_path_end(self, s_m: float, path_error_m: float) -> bool:
        """Whether a controller update at s(t) = ``s_m`` with the payload ``path_error_m`` [m] off
        the path ends the run (``reached_path_end``; never without ``path_length_m``)."""
        return self.path_length_m is not None and reached_path_end(self.path_length_m, s_m, path_error_m)

    def adapted_commands(self, v_c: np.ndarray) -> np.ndarray:
        """Every adapter's commands for v_c (n, 4) on the present state (one period), each row as
        long as the testbed's (zero past a kind's own commands)."""
        states = vehicle_states(self.testbed)
        commands = np.zeros_like(self.testbed.servo_cmd)
        for i, adapter in enumerate(self.adapters):
            command = adapter.update(v_c[i], states[i], self._adapt_dt)
            commands[i, : command.size] = command
        return commands

    # -- what is recorded and sent -----------------------------------------------------------

    def compact_states(self) -> CompactStates:
        """The fleet's state now (fresh arrays)."""
        tb = self.testbed
        flaps = tb.flapping_rad()
        return CompactStates(
            tb.position_enu(),
            tb.velocity_enu(),
            tb.attitude_enu(),
            tb.body_rates_flu(),
            tb.rotor_speed_rad_s(),
            flaps[:, 0],
            flaps[:, 1],
            tb.euler_flu_enu(),
        )

    def actuator_commands(self) -> np.ndarray:
        """The commands held now (n, command width), each row its kind's commands then zeros
        (``ActuatorCommand.command``: the first command_size of a row)."""
        return self.testbed.servo_cmd.copy()

    def cable_forces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cable-force readings now (fresh arrays): forces (n, 3) [N, ENU], norms f_i (n,) [N]
        and the controller's filtered norms (n,) [N] as of its newest tick (the raw norms before
        its first)."""
        tb = self.testbed
        return tb.cable_force_enu.copy(), tb.cable_force_norm_n(), self.filtered_force_n.copy()

    def cable_chains(self) -> np.ndarray:
        """Each cable as a polyline (n, masses + 2, 3) [m, ENU]: joint, point masses, payload."""
        tb = self.testbed
        c = tb.cables
        if c is None:
            raise ValueError("the testbed has no cables")
        joints = tb.joint_position_enu()[:, None, :]
        payload = np.broadcast_to(c.payload_pos_enu, (tb.n_vehicles, 1, 3))
        return np.concatenate((joints, c.mass_pos_enu, payload), axis=1)

    # -- the embedded run --------------------------------------------------------------------

    def controller_inputs(self, scans: list | None) -> tuple:
        """The arguments of ``NsbController.update`` for the testbed's present state and the
        ``scans`` given: (t [s], positions, velocities, yaws, payload position and velocity,
        cable-force norms, scans), ENU."""
        tb = self.testbed
        payload_pos = tb.payload_position_enu()
        payload_vel = tb.payload_velocity_enu()
        if payload_pos is None:
            # Without payload the formation centre stands in for it (h = 0).
            payload_pos = tb.position_enu().mean(axis=0)
            payload_vel = tb.velocity_enu().mean(axis=0)
        return (
            tb.time_s,
            tb.position_enu(),
            tb.velocity_enu(),
            tb.yaw_enu(),
            payload_pos,
            payload_vel,
            tb.cable_force_norm_n(),
            scans,
        )

    def _run_controller(self, period: Period) -> None:
        tb = self.testbed
        if self.velocity_source is not None:
            self.v_c = np.asarray(self.velocity_source(tb.time_s, tb), dtype=float).reshape(tb.n_vehicles, 4)
        else:
            scans = tb.latest_scans
            fresh = None
            if scans and scans[0].stamp_s > self._controller_scan_s:
                self._controller_scan_s = scans[0].stamp_s
                fresh = [(s.range_m, s.azimuth_rad, s.elevation_rad) for s in scans]
            assert self.controller is not None  # the constructor takes a controller or a velocity source
            v_c, self.status = self.controller.update(*self.controller_inputs(fresh))
            self.v_c = np.array(v_c, dtype=float)
            period.status = self.status
            if self.metrics is not None:
                self.metrics.on_controller(period.time_s, self.status)
        period.v_c = self.v_c.copy()
        if self.metrics is not None:
            self.metrics.on_command(period.time_s, self.v_c)

    def run(
        self,
        duration_s: float,
        observer: Callable[[Period], None] | None = None,
        end_when: Callable[[ControllerStatus], bool] | None = None,
        sample_period_s: float | None = None,
    ) -> None:
        """Run for ``duration_s`` [s] of simulated time with the controller in-process, calling
        ``observer`` at every period start where something is due (after the controller's
        update) and with the closing samples (``end_sample``). ``end_when`` returning True for
        an update's status ends the run one period
        later. ``sample_period_s``: as in ``start``."""
        self.start(duration_s, sample_period_s)
        fused = self._fused_arrays()
        tb = self.testbed
        while (period := self.begin_period()) is not None:
            if period.controller_due:
                self._run_controller(period)
                if period.status is not None and end_when is not None and end_when(period.status):
                    self._ending = True
            if observer is not None:
                observer(period)
            if fused is None:
                self.end_period(self.adapted_commands(self.v_c))
                continue
            n_ticks = 1 if self._ending else ticks_until(period.time_s, self._next_event_s(), self._adapt_dt)
            tb.step_adapted(self.v_c, fused[0], fused[1], n_ticks, self.steps)
            self.index += n_ticks
        if observer is not None and (closing := self.end_sample()) is not None:
            observer(closing)

    def _next_event_s(self) -> float:
        """The next time [s] something is due: controller, scan, a recording sample, the end."""
        return min(
            self._controller_due.next_s,
            self.testbed.next_scan_s,
            self._state_due.next_s,
            self._viewer_due.next_s,
            self._marker_due.next_s,
            self._end_s,
        )

    def _fused_arrays(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The adapters' memory and constants stacked (n, .) for the kernel, rows as long as the
        longest adapter's (None unless every adapter is its vehicle kind's fused one); each
        adapter's own arrays become views of its row, so the kernel updates the adapters in place."""
        return stack_fused_arrays(self.adapters, self.testbed)


def stack_fused_arrays(
    adapters: Sequence[VehicleAdapter], testbed: Testbed
) -> tuple[np.ndarray, np.ndarray] | None:
    """``LoopEngine._fused_arrays`` for ``adapters`` on ``testbed``'s fleet."""
    kinds = [v.kind for v in testbed.vehicles]
    if not all(isinstance(a, FusedAdapter) and a.kind == k for a, k in zip(adapters, kinds, strict=True)):
        return None
    fused = [a for a in adapters if isinstance(a, FusedAdapter)]
    memory = np.zeros((len(fused), max(a.memory.size for a in fused)))
    constants = np.zeros((len(fused), max(a.constants.size for a in fused)))
    for i, adapter in enumerate(fused):
        memory[i, : adapter.memory.size] = adapter.memory
        constants[i, : adapter.constants.size] = adapter.constants
        adapter.memory = memory[i, : adapter.memory.size]
        adapter.constants = constants[i, : adapter.constants.size]
    return memory, constants
