"""Real-time mode of the node graph (ROS-free): latency statistics, the pacing of the simulator,
and the one fallback of a command stream (hold the last v_c, then hover) that the adaptation
node applies to its v_c stream and the simulator to each vehicle's servo stream."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from nsb_transport.engine import LoopEngine
from nsb_transport.sim.testbed import vehicle_states

OK, HOLD, SAFE = "ok", "hold", "safe"  # the states of a watched stream
# /uav{i}/<this>: an adaptation node's fallback events (std_msgs/String, JSON), which the
# simulator adds to its own in summary.json's graph.fallback_events and on /sim/events.
FALLBACK_TOPIC = "fallback_events"
EVENT_LOG_PREFIX = "nsb_transport fallback event: "  # a line of the simulator's log: JSON follows
# A stream that never delivered is silent from its start plus this [s]: a node's first command
# may take longer (discovery, its first trim) than the steady timeout.
STARTUP_GRACE_S = 1.0


class LatencyStats:
    """Latency samples [s] (state published -> servo command received) and their percentiles."""

    def __init__(self) -> None:
        self._samples: list[float] = []

    def add(self, latency_s: float) -> None:
        """One sample [s]."""
        self._samples.append(latency_s)

    def percentiles_ms(self) -> dict[str, float | int | None]:
        """count, p50, p99 and max [ms] (None without samples)."""
        if not self._samples:
            return {"count": 0, "p50": None, "p99": None, "max": None}
        a = np.asarray(self._samples) * 1e3
        return {
            "count": int(a.size),
            "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)),
            "max": float(a.max()),
        }


class CommandWatchdog:
    """A command stream watched against a timeout: ``fresh(t)`` on every command received at
    time t [s]; ``state(t)`` says OK, HOLD (silent for more than ``timeout_s``: keep the last
    v_c) or SAFE (silent for more than ``timeout_s + hold_s``: v_c = 0, hover). Before the first
    command the stream counts as silent from ``start_s``. ``update(t)`` keeps the state in
    ``mode`` and returns it when it changed (else None)."""

    def __init__(self, timeout_s: float, hold_s: float, start_s: float) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ValueError(f"timeout_s must be a finite number > 0 [s], got {timeout_s!r}")
        if not (math.isfinite(hold_s) and hold_s >= 0.0):
            raise ValueError(f"hold_s must be a finite number >= 0 [s], got {hold_s!r}")
        self.timeout_s = timeout_s
        self.hold_s = hold_s
        self.last_s = start_s
        self.mode = OK

    def fresh(self, t_s: float) -> None:
        """A command arrived at ``t_s`` [s]."""
        self.last_s = t_s

    def state(self, t_s: float) -> str:
        """OK, HOLD or SAFE at ``t_s`` [s]."""
        silent = t_s - self.last_s
        if silent <= self.timeout_s:
            return OK
        return HOLD if silent <= self.timeout_s + self.hold_s else SAFE

    def update(self, t_s: float) -> str | None:
        """The state at ``t_s`` [s] if it differs from the previous one (which it replaces)."""
        state = self.state(t_s)
        if state == self.mode:
            return None
        self.mode = state
        return state

    def v_c(self, last_v_c: np.ndarray) -> np.ndarray:
        """The v_c (4,) to fly in the present mode: the last one, or hover (zero) once SAFE."""
        return np.zeros(4) if self.mode == SAFE else last_v_c


def watchdog_events(
    previous: str, change: str, *, t_s: float, vehicle: int, node: str, lost: str, stream: str,
    kind: str, silent_s: float, hold_s: float, held_v_c: np.ndarray,
) -> list[dict]:  # fmt: skip
    """The fallback events (``t_s`` [s] of sim time, ``vehicle`` from 1, ``node`` that falls
    back, the node it ``lost``, ``event``, ``detail``) of a watchdog's change ``previous`` ->
    ``change`` on ``stream`` (e.g. "servo commands"); events are ``<kind>_timeout``, ``hover``,
    ``<kind>_resumed``."""
    base = {"t_s": t_s, "vehicle": vehicle, "node": node, "lost": lost}
    if change == OK:
        return [base | {"event": f"{kind}_resumed", "detail": f"{stream} again: fallback off"}]
    events = []
    if previous == OK:
        held = np.round(held_v_c, 3).tolist()
        detail = (
            f"no {stream} for {silent_s * 1e3:.0f} ms of sim time: holding v_c {held} for {hold_s:g} s, "
            "then hover"
        )
        events.append(base | {"event": f"{kind}_timeout", "detail": detail, "silent_s": silent_s})
    if change == SAFE:
        events.append(base | {"event": "hover", "detail": f"fallback: v_c held {hold_s:g} s, now hovering"})
    return events


def event_line(event: dict) -> str:
    """A fallback event in one line for a log or the console."""
    who = f"{event.get('node', '?')} (vehicle {event['vehicle']})"
    return f"t = {event['t_s']:.3f} s, {who}: {event['event']}: {event['detail']}"


class Pacer:
    """Paces the simulator's periods to the wall clock: a period's commands are due one period
    after its states. A simulator behind by more than ``resync_s`` [s] starts again from now
    (counted, the lag kept) rather than racing through late periods."""

    def __init__(self, period_s: float, resync_s: float) -> None:
        self.period_s = period_s
        self.resync_s = resync_s
        self.deadline = time.perf_counter()
        self.overruns = 0
        self.resyncs = 0
        self.max_lag_s = 0.0

    def summary(self) -> dict:
        """The pacing keys of summary.json's ``graph``."""
        return {
            "deadline_s": self.period_s,
            "sim_overruns": self.overruns,
            "sim_resyncs": self.resyncs,
            "sim_max_lag_ms": self.max_lag_s * 1e3,
        }

    def wait(self, spin_once: Callable[[float], None]) -> None:
        """Take messages (``spin_once(timeout [s])``) until this period's deadline."""
        self.deadline += self.period_s
        now = time.perf_counter()
        if now > self.deadline:
            self.overruns += 1
            self.max_lag_s = max(self.max_lag_s, now - self.deadline)
            if now - self.deadline > self.resync_s:
                self.resyncs += 1
                self.deadline = now
        while True:
            spin_once(max(0.0, self.deadline - time.perf_counter()))
            if time.perf_counter() >= self.deadline:
                return


class ServoStreams:
    """The simulator's view of each vehicle's servo commands: the newest ones (``cmd``, with the
    stamps ``ns`` of the states they answer, -1 before the first), and their latency from the
    state's publication. In real time the newest are flown (late ones late); a period whose own
    answer is missing is a missed deadline (a late command if an older one is flown); a vehicle
    whose answers stop for ``timeout_s`` [s] of sim time is flown by the engine's adaptation
    stage for it (its onboard fail-safe) with the watchdog's v_c: the last one for ``hold_s``,
    then hover. Each change is an event (dict) in ``events``, also given to ``on_event``."""

    def __init__(
        self, engine: LoopEngine, timeout_s: float, hold_s: float, on_event: Callable[[dict], None]
    ) -> None:
        self.engine = engine
        n = engine.testbed.n_vehicles
        self.cmd = engine.testbed.servo_cmd.copy()  # the trim commands until the first answers
        self.ns = [-1] * n
        self.latency = LatencyStats()
        self._sent: dict[int, float] = {}  # wall time [s, perf_counter] each state went out
        start_s = engine.testbed.time_s + STARTUP_GRACE_S
        self.watchdogs = [CommandWatchdog(timeout_s, hold_s, start_s) for _ in range(n)]
        self.missed_deadlines = [0] * n
        self.late_commands = [0] * n
        self.events: list[dict] = []
        self._on_event = on_event

    def sent(self, ns: int) -> None:
        """The states of stamp ``ns`` [ns] go out now."""
        self._sent[ns] = time.perf_counter()
        self._sent.pop(ns - 200 * round(self.engine.adaptation_period_s * 1e9), None)

    def received(self, i: int, ns: int, cmd: Sequence[float]) -> None:
        """Vehicle ``i``'s (from 0) command ``cmd`` answering the states of stamp ``ns`` [ns]."""
        if ns <= self.ns[i]:
            return
        self.ns[i] = ns
        self.cmd[i, : len(cmd)] = cmd  # a kind's commands; zeros past them, as the testbed's rows
        sent = self._sent.get(ns)
        if sent is not None:
            self.latency.add(time.perf_counter() - sent)

    def late(self, ns: int) -> list[int]:
        """Vehicles (from 1) with no answer yet to the states of stamp ``ns`` [ns]."""
        return [i + 1 for i, answered in enumerate(self.ns) if answered < ns]

    def commands(self, ns: int, v_c: np.ndarray) -> np.ndarray:
        """Real time: the commands (n, .) for the period of stamp ``ns`` [ns], v_c (n, 4) the
        newest velocity commands."""
        engine = self.engine
        cmd = self.cmd.copy()
        states = None
        t = ns / 1e9
        for i, watchdog in enumerate(self.watchdogs):
            if self.ns[i] < ns and watchdog.mode == OK:
                self.missed_deadlines[i] += 1
                self.late_commands[i] += self.ns[i] >= 0
            previous = watchdog.mode
            if self.ns[i] >= 0:
                watchdog.fresh(self.ns[i] / 1e9)
            change = watchdog.update(t)
            if change is not None:
                self._report(i, previous, change, t - watchdog.last_s, v_c[i])
            if watchdog.mode == OK:
                continue
            states = states or vehicle_states(engine.testbed)
            if previous == OK:
                engine.adapters[i].reset(states[i])
            command = engine.adapters[i].update(watchdog.v_c(v_c[i]), states[i], engine.adaptation_period_s)
            cmd[i, : command.size] = command
        return cmd

    def summary(self) -> dict:
        """The real-time keys of summary.json's ``graph``."""
        return {
            "state_to_servo_latency_ms": self.latency.percentiles_ms(),
            "missed_deadlines": self.missed_deadlines,
            "late_commands": self.late_commands,
        }

    def _report(self, i: int, previous: str, change: str, silent_s: float, v_c: np.ndarray) -> None:
        for event in watchdog_events(
            previous, change, t_s=self.engine.testbed.time_s, vehicle=i + 1, node="/sim",
            lost=f"/uav{i + 1}/adaptation", stream="servo commands", kind="servo", silent_s=silent_s,
            hold_s=self.watchdogs[i].hold_s, held_v_c=v_c,
        ):  # fmt: skip
            self.events.append(event)
            self._on_event(event)
