"""The multi-rate closed loop of the paper's Fig. 4 in one process: physics at 1 kHz, one
adaptation stage per vehicle at 500 Hz, the kinematic formation controller at 60 Hz, each LiDAR
at its own rate.

Phasing (the paper leaves it open, VI-C): time advances in adaptation periods of 2 ms (two
physics steps). At the start of every adaptation period the controller runs first if its
60 Hz tick has come (the first 2 ms tick at or after k/60 s, so its period alternates between
16 and 18 ms and averages 1/60 s), on the state measured at that instant and the scans taken
since its previous run; then every adapter turns the newest v_c and its vehicle's state into
servo commands, which the physics holds over the period.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from nsb_transport.control.adaptation import VehicleAdapter, vehicle_states
from nsb_transport.control.controller import ControllerStatus, NsbController
from nsb_transport.control.xcell_adaptation import XCellAdaptation
from nsb_transport.sim.testbed import Testbed

# Velocity commands from somewhere other than the NSB controller (tests, manual flight):
# (time [s], testbed) -> v_c (n, 4) [m/s, m/s, m/s, rad/s].
VelocitySource = Callable[[float, Testbed], np.ndarray]


# Times closer than this [s] are the same instant: a tick "at or after" an event time accepts
# the float rounding of times accumulated over a run (~1e-10 s after 10^4 controller periods).
TIME_TOLERANCE_S = 1e-9


def ticks_until(t_s: float, event_s: float, tick_s: float) -> int:
    """Ticks of ``tick_s`` [s] from ``t_s`` to the first tick at or after ``event_s`` [s] (within
    TIME_TOLERANCE_S, the controller-due rule), at least 1."""
    return max(1, math.ceil((event_s - t_s - TIME_TOLERANCE_S) / tick_s))


@dataclass(frozen=True)
class LoopRates:
    """Rates of the loop stages [Hz]; the physics rate is the testbed's. A scenario's come from
    ``adaptation.rate_hz`` and ``controller.rate_hz`` (``Scenario.rates``).

    adaptation_hz: adaptation stage rate (VI-C: 500 Hz); the physics rate must be a whole
        multiple of it.
    controller_hz: formation controller rate (VI-C: 60 Hz); at most the adaptation rate.
    """

    adaptation_hz: float = 500.0
    controller_hz: float = 60.0

    def __post_init__(self) -> None:
        for name in ("adaptation_hz", "controller_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a finite number > 0 [Hz], got {value!r}")

    def physics_steps_per_adaptation(self, physics_step_s: float) -> int:
        """Physics steps in one adaptation period; raises ValueError if not a whole number."""
        ratio = 1.0 / (self.adaptation_hz * physics_step_s)
        steps = round(ratio)
        if steps < 1 or abs(ratio - steps) > 1e-9:
            raise ValueError(
                f"adaptation_hz = {self.adaptation_hz} must divide the physics rate "
                f"{1.0 / physics_step_s:g} Hz"
            )
        if not 0.0 < self.controller_hz <= self.adaptation_hz:
            raise ValueError(f"controller_hz must be in (0, adaptation_hz], got {self.controller_hz}")
        return steps


@dataclass(frozen=True)
class LoopTick:
    """What one adaptation period started from: time [s], the commands in force and, when the
    controller ran at this tick, its status (else None)."""

    time_s: float
    v_c: np.ndarray  # (n, 4) [m/s, m/s, m/s, rad/s]
    servo_cmd: np.ndarray  # (n, command size)
    status: ControllerStatus | None


class ClosedLoop:
    """Testbed + adapters + (NSB controller or another velocity source), stepped together."""

    def __init__(
        self,
        testbed: Testbed,
        adapters: Sequence[VehicleAdapter],
        controller: NsbController | None = None,
        velocity_source: VelocitySource | None = None,
        rates: LoopRates | None = None,
    ) -> None:
        if (controller is None) == (velocity_source is None):
            raise ValueError("ClosedLoop needs exactly one of controller and velocity_source")
        if len(adapters) != testbed.n_vehicles:
            raise ValueError(f"{len(adapters)} adapters for {testbed.n_vehicles} vehicles: need one each")
        self.testbed = testbed
        self.adapters = list(adapters)
        self.controller = controller
        self.velocity_source = velocity_source
        self.rates = rates or LoopRates()
        self._steps = self.rates.physics_steps_per_adaptation(testbed.params.physics_step_s)
        self._adapt_dt = self._steps * testbed.params.physics_step_s
        self._controller_period = 1.0 / self.rates.controller_hz
        self._next_controller_s = testbed.time_s
        self._scan_stamp_s = -np.inf
        self.v_c = np.zeros((testbed.n_vehicles, 4))
        self.status: ControllerStatus | None = None
        for adapter, state in zip(self.adapters, vehicle_states(testbed), strict=True):
            adapter.reset(state)

    @property
    def adaptation_period_s(self) -> float:
        """Time between adaptation ticks [s] (2 ms at the paper's rates)."""
        return self._adapt_dt

    def _new_scans(self) -> list | None:
        scans = self.testbed.latest_scans
        if not scans or scans[0].stamp_s <= self._scan_stamp_s:
            return None
        self._scan_stamp_s = scans[0].stamp_s
        return [(s.range_m, s.azimuth_rad, s.elevation_rad) for s in scans]

    def _run_controller(self) -> ControllerStatus | None:
        tb = self.testbed
        if self.velocity_source is not None:
            self.v_c = np.asarray(self.velocity_source(tb.time_s, tb), dtype=float).reshape(tb.n_vehicles, 4)
            return None
        self.v_c, self.status = self.controller.update(*self.controller_inputs(self._new_scans()))
        return self.status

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

    def _controller_if_due(self) -> ControllerStatus | None:
        """Run the controller if its tick has come (see the module docstring); its status."""
        if self.testbed.time_s < self._next_controller_s - TIME_TOLERANCE_S:
            return None
        self._next_controller_s += self._controller_period
        return self._run_controller()

    def tick(self) -> LoopTick:
        """One adaptation period: controller (when due), adapters, physics."""
        tb = self.testbed
        status = self._controller_if_due()
        states = vehicle_states(tb)
        cmd = np.array(
            [a.update(self.v_c[i], states[i], self._adapt_dt) for i, a in enumerate(self.adapters)]
        )
        tick = LoopTick(tb.time_s, self.v_c.copy(), cmd, status)
        tb.step(cmd, n_steps=self._steps)
        return tick

    def run(
        self,
        duration_s: float,
        observer: Callable[[LoopTick], None] | None = None,
        end_when: Callable[[ControllerStatus], bool] | None = None,
        sample_period_s: float | None = None,
    ) -> None:
        """Run for ``duration_s`` [s] of simulated time, calling ``observer`` after every
        segment. ``end_when`` returning True for the status of a controller update ends the run
        one adaptation period later (the commands of that update act for one period), as the
        node graph's simulator ends it.

        When every adapter is an ``XCellAdaptation`` the adaptation stage runs inside the
        physics kernel (``Testbed.step_adapted``), the same arithmetic in one call per segment;
        a segment then lasts until the next controller tick, LiDAR scan or multiple of
        ``sample_period_s`` [s] (the observer's own rate). Otherwise a segment is one
        adaptation period (``tick``)."""
        end_s = self.testbed.time_s + duration_s - 1e-9
        fused = self._fused_arrays()
        next_sample_s = self.testbed.time_s
        while self.testbed.time_s < end_s:
            if fused is None:
                tick = self.tick()
            else:
                if sample_period_s is not None and self.testbed.time_s >= next_sample_s - TIME_TOLERANCE_S:
                    next_sample_s += sample_period_s
                tick = self._fused_segment(
                    fused, min(end_s, next_sample_s if sample_period_s else end_s), end_when
                )
            if observer is not None:
                observer(tick)
            if end_when is not None and tick.status is not None and end_when(tick.status):
                return

    def _fused_arrays(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The adapters' memory and constants stacked (n, .) for the kernel; each adapter's own
        arrays become rows of them, so the kernel updates the adapters in place."""
        if not all(isinstance(a, XCellAdaptation) for a in self.adapters):
            return None
        memory = np.array([a.memory for a in self.adapters])
        constants = np.array([a.constants for a in self.adapters])
        for i, adapter in enumerate(self.adapters):
            adapter.memory = memory[i]
            adapter.constants = constants[i]
        return memory, constants

    def _fused_segment(
        self,
        fused: tuple[np.ndarray, np.ndarray],
        until_s: float,
        end_when: Callable[[ControllerStatus], bool] | None = None,
    ) -> LoopTick:
        tb = self.testbed
        t = tb.time_s
        status = self._controller_if_due()
        if status is not None and end_when is not None and end_when(status):
            n_ticks = 1  # the last period of the run
        else:
            segment_end = min(self._next_controller_s, tb.next_scan_s, until_s)
            n_ticks = ticks_until(t, segment_end, self._adapt_dt)
        v_c = self.v_c.copy()
        tb.step_adapted(v_c, fused[0], fused[1], n_ticks, self._steps)
        return LoopTick(t, v_c, tb.servo_cmd.copy(), status)
