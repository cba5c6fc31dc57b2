"""The embedded runner: one scenario, one process, no DDS.

It builds the testbed, the NSB controller and one adaptation stage per vehicle from a
``Scenario``, runs the closed loop at the paper's rates (physics 1 kHz, adaptation 500 Hz,
controller 60 Hz, LiDAR at its rate), records the run as a rosbag2 MCAP bag, accumulates the
metrics, and leaves a run directory::

    RUN_DIR/bag/            rosbag2 bag (metadata.yaml + MCAP)
    RUN_DIR/scenario.yaml   the scenario as loaded
    RUN_DIR/summary.json    metrics, checks, zones, timing, completion
    RUN_DIR/*.png           Fig. 5 and Fig. 6

Ctrl-C (or SIGTERM) ends the run early: the bag is closed readable and the summary says
``complete: false``; in set-up it removes the run directory, while the figures are drawn it
leaves the whole run without figures (``RunInterruptedError`` says which). A write that fails
(disk full, permissions, I/O error) ends the run with ``RunFaultError`` (one line) after the run
directory is left as consistent as the disk allows: the bag's writer is stopped (its whole
chunks stay, ``nsb-transport recover RUN_DIR`` rebuilds the index and metadata.yaml; the runner
does that at once if the disk has room), and summary.json is written with ``error`` set, into
the space the run held free until then (``nsb_transport.faults``). Each run has an id
(``new_run_id``, or the caller's): in every project message of its bag and in summary.json.
"""

from __future__ import annotations

import contextlib
import json
import math
import secrets
import shutil
import signal
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from nsb_transport.analysis.metrics import RunMetrics
from nsb_transport.bag.scene import ViewerSample, ViewerStreams
from nsb_transport.bag.writer import RunBagWriter
from nsb_transport.composition import build_loop, run_metrics, warm_up
from nsb_transport.control.controller import ControllerStatus
from nsb_transport.engine import LoopEngine, Period, Schedule
from nsb_transport.faults import fault_message, release_disk, reserve_disk
from nsb_transport.live import LiveViewError
from nsb_transport.scenario import Scenario
from nsb_transport.sensors.lidar import LidarScan
from nsb_transport.sim.testbed import SimulationDivergedError

if TYPE_CHECKING:
    from nsb_transport.live import LiveView

PATH_SUMMARY_POINTS = 2000  # samples of the desired path kept in summary.json for the figures

# The recorder writes its samples in blocks of this much sim time [s] (``Recorder``).
RECORD_BLOCK_S = 0.5
INTERRUPTS = (signal.SIGINT, signal.SIGTERM)  # end a run early, its bag readable


@dataclass
class RunResult:
    """What a run left: its directory, summary, figures, and how it ended."""

    run_dir: Path
    summary: dict
    figures: list[Path] = field(default_factory=list)
    complete: bool = False
    error: str | None = None


RUN_ID_BYTES = 4  # a run id is this many random bytes in hex: 8 digits, 4e9 ids


def new_run_id() -> str:
    """A fresh run id: ``RUN_ID_BYTES`` random bytes as lower-case hex (``nsb_ros.run_id``)."""
    return secrets.token_hex(RUN_ID_BYTES)


def run_summary(
    metrics: RunMetrics,
    scenario: Scenario,
    loop: LoopEngine,
    *,
    complete: bool,
    error: str | None,
    setup_s: float,
    compile_s: float,
    wall_s: float,
    s_m: float,
    cpu_s: float = math.nan,
    run_id: str = "",
) -> dict:
    """summary.json of a run: the metrics plus the scenario, outcome, timing and rates.
    wall_s: wall time of the loop [s], compile time excluded; cpu_s: the process's CPU time over
    the loop [s] (on a shared machine the cost, where wall time is the share it got); s_m: the
    last s(t) [m]; run_id: the run's id."""
    tb = loop.testbed
    length = scenario.path.length_m
    summary = metrics.summary(
        complete=complete,
        sim_time_s=tb.time_s,
        wall_time_s=wall_s + compile_s,
        path_progress=s_m / length,
        compile_time_s=compile_s,
        path_points_m=scenario.path.position(np.linspace(0.0, length, PATH_SUMMARY_POINTS)),
    )
    summary["scenario"] = scenario.name
    summary["run_id"] = run_id
    summary["error"] = error
    summary["setup_time_s"] = setup_s
    summary["loop_cpu_time_s"] = cpu_s
    summary["rates_hz"] = {
        "physics": 1.0 / tb.params.physics_step_s,
        "adaptation": loop.rates.adaptation_hz,
        "controller": loop.rates.controller_hz,
        "lidar": scenario.lidar.rate_hz,
    }
    summary["record_hz"] = {
        "states": scenario.record.states_hz,
        "viewer": scenario.record.viewer_hz,
        "scans": scenario.record.scans_hz,
        "markers": scenario.record.markers_hz,
    }
    return summary


class Recorder:
    """Writes what the engine's periods say is due into the bag (``LoopEngine``: each stream
    at the first period start at or after its multiples of 1 / rate, the state at that start).

    Each sample is taken when the run reaches it (copies of the arrays) and written with the
    others of its block of ``block_s`` [s] of sim time: the writing code then runs over hundreds
    of messages in a row instead of a few between physics calls, ~3x cheaper per message. Within
    a block the messages of each topic are in time order. ``flush`` writes what is held; the
    runner calls it at the end of the run, also after an error or Ctrl-C.
    """

    def __init__(
        self, writer: RunBagWriter, scenario: Scenario, engine: LoopEngine, block_s: float = RECORD_BLOCK_S
    ) -> None:
        self.writer = writer
        self.engine = engine
        self.viewer = ViewerStreams(scenario, engine, writer.store)  # /tf, /tf_static, /markers, /scene
        self._flush_due = Schedule(block_s, start_s=block_s)
        self._ticks: list[tuple[float, np.ndarray, ControllerStatus]] = []
        self._samples: list[tuple] = []
        self._servo: list[tuple[float, np.ndarray]] = []
        self._scans: list[tuple[int, LidarScan]] = []
        self._viewer: list[ViewerSample] = []

    def record(self, period: Period) -> None:
        """Take what is due at this period start: the controller's update, and the state the
        period starts from; write the block once it is complete."""
        e = self.engine
        tb = e.testbed
        t = period.time_s
        if period.status is not None:
            assert period.v_c is not None  # given with the update
            self._ticks.append((t, period.v_c, period.status))
        if period.state_sample or period.viewer_sample:
            self._samples.append(
                (
                    t,
                    period.state_sample,
                    period.viewer_sample,
                    *e.compact_states(),
                    *e.cable_forces(),
                    tb.payload_position_enu(),
                    tb.payload_velocity_enu(),
                )
            )
            if period.state_sample and period.index > 0:
                # The commands that flew the period just ended, stamped with its start.
                self._servo.append((t - e.adaptation_period_s, e.actuator_commands()))
        if period.record_scans:
            assert period.scans is not None  # record_scans: there are new scans
            self._scans += enumerate(period.scans, start=1)
        if (sample := self.viewer.sample(period)) is not None:
            self._viewer.append(sample)
        if self._flush_due.due(t):
            self.flush()

    def flush(self) -> None:
        """Write every sample held; Ctrl-C or SIGTERM meanwhile takes effect once it is done, so
        a block is never written twice or in part."""
        w = self.writer
        with _interrupts_deferred():
            try:
                self._write_ticks(w)
                self._write_samples(w)
                for i, scan in self._scans:
                    w.write_scan(
                        scan.stamp_s,
                        i,
                        scan.points_sensor,
                        scan.range_m,
                        scan.azimuth_rad,
                        scan.elevation_rad,
                    )
                for sample in self._viewer:
                    w.write_viewer(self.viewer.messages(sample))
            finally:  # held samples are written once, whatever happens
                self._ticks.clear()
                self._samples.clear()
                self._servo.clear()
                self._scans.clear()
                self._viewer.clear()

    def _write_ticks(self, w: RunBagWriter) -> None:
        if not self._ticks:
            return
        w.write_cmd_vels(np.array([t for t, _, _ in self._ticks]), np.array([v for _, v, _ in self._ticks]))
        for t, _, st in self._ticks:
            w.write_status(
                t,
                st.path_error_m,
                st.formation_error_m,
                st.s_m,
                st.speed_m_s,
                st.measured_shares,
                st.load_shares,
                st.active_pairs + 1,
                float(st.pair_distance_m.min()) if st.pair_distance_m.size else math.inf,
                obstacle_active_vehicles=np.flatnonzero(np.any(st.fictitious_force_world != 0.0, axis=1)) + 1,
            )

    def _write_samples(self, w: RunBagWriter) -> None:
        if self._servo:
            servo_t, servo = (np.array(c) for c in zip(*self._servo, strict=True))
            w.write_actuator_cmds(servo_t, servo)
        if not self._samples:
            return
        columns = (np.array(column) for column in zip(*self._samples, strict=True))
        t, state, viewer, pos, vel, quat, rates, rotor, a1, b1, euler, force, norm, filtered, *rest = columns
        payload_pos, payload_vel = rest
        if state.any():
            ts = t[state]
            for time_s in ts.tolist():
                w.write_clock(time_s)
            w.write_compact_states(
                ts, pos[state], vel[state], quat[state], rates[state], rotor[state], a1[state], b1[state],
                euler[state],
            )  # fmt: skip
            w.write_cable_forces(ts, force[state], norm[state], filtered[state], wrench=False)
            if self.engine.testbed.cables is not None:
                w.write_payload_state(ts, payload_pos[state], payload_vel[state])
        if viewer.any():
            tv = t[viewer]
            w.write_cable_forces(tv, force[viewer], norm[viewer], filtered[viewer], reading=False)
            w.write_vehicle_states(tv, pos[viewer], quat[viewer], vel[viewer], rates[viewer])


class ProgressStream(Protocol):
    """Where a run's progress goes: a text stream (sys.stderr) or a stand-in that drops it."""

    def write(self, text: str, /) -> object: ...

    def flush(self) -> None: ...

    def isatty(self) -> bool: ...


class Progress:
    """One-line progress bar on a terminal (sim time, real-time factor, path progress); silent
    when the stream is not a tty."""

    def __init__(self, stream: ProgressStream, enabled: bool | None = None) -> None:
        self.stream = stream
        self.enabled = stream.isatty() if enabled is None else enabled
        self._last_wall = 0.0
        self._start = time.perf_counter()

    def update(self, sim_s: float, path_fraction: float, force: bool = False) -> None:
        """Redraw at most five times a second."""
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last_wall < 0.2:
            return
        self._last_wall = now
        rtf = sim_s / max(now - self._start, 1e-9)
        width = 30
        filled = int(round(width * min(1.0, path_fraction)))
        bar = "#" * filled + "-" * (width - filled)
        self.stream.write(
            f"\r[{bar}] path {100 * path_fraction:5.1f} %  t = {sim_s:7.1f} s  {rtf:5.1f}x real time"
        )
        self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _raise_keyboard_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


_deferring: list[bool] = []  # inside an _interrupts_deferred block


@contextlib.contextmanager
def _interrupts_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM inside the block are held and raised (KeyboardInterrupt) at its end;
    inside another such block, at the end of the outermost."""
    if _deferring:
        yield
        return
    caught: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum)) for sig in INTERRUPTS}
    _deferring.append(True)
    try:
        yield
    finally:
        _deferring.pop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if caught:
        raise KeyboardInterrupt


class RunDirError(FileExistsError):
    """The run directory cannot be used: it exists, is a file, or cannot be created."""


class RunInterruptedError(KeyboardInterrupt):
    """Ctrl-C or SIGTERM outside the loop (set-up, figures): the message says what is left."""


class RunFaultError(Exception):
    """A write failed (disk full, permissions, I/O): the run ended; the message says what and
    where in one line."""


def close_stopped_bag(bag_dir: Path) -> str:
    """Rebuild the index and metadata.yaml of the bag in ``bag_dir`` whose writer was stopped by
    a write error, from its whole chunks (``recover_bag``), if the disk has room for that now;
    what became of the bag, for the run's one line."""
    from nsb_transport.bag.check import recover_bag
    from nsb_transport.bag.types import BagError

    try:
        recovery = recover_bag(bag_dir)
    except (OSError, BagError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else str(exc)
        return f"the bag is not closed ({reason}; `nsb-transport recover {bag_dir.parent}` closes it)"
    return f"the bag is closed with the {recovery.messages} messages of its whole chunks"


def write_summary(run_dir: Path, summary: dict) -> None:
    """``run_dir/summary.json`` (written whole to a temporary file, then renamed), after the
    disk reserve is released; RunFaultError if it cannot be written."""
    release_disk(run_dir)
    path = Path(run_dir, "summary.json")
    temporary = path.with_suffix(".json.tmp")
    try:
        temporary.write_text(json.dumps(summary, indent=2, default=json_default, allow_nan=False))
        temporary.replace(path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            temporary.unlink(missing_ok=True)
        raise RunFaultError(fault_message(exc, str(path))) from None


def prepare_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Create the empty run directory ``run_dir``; an existing directory is replaced only with
    ``overwrite``, an existing file never. RunDirError names the problem (permissions too)."""
    try:
        if run_dir.exists() or run_dir.is_symlink():
            if not run_dir.is_dir():
                raise RunDirError(f"run directory {run_dir} exists and is not a directory (use another name)")
            if not overwrite:
                raise RunDirError(f"run directory {run_dir} exists (use another name or --overwrite)")
            try:
                shutil.rmtree(run_dir)
            except OSError as exc:
                raise RunDirError(f"cannot replace run directory {run_dir}: {exc.strerror or exc}") from exc
        run_dir.mkdir(parents=True)
    except RunDirError:
        raise
    except OSError as exc:
        raise RunDirError(f"cannot create run directory {run_dir}: {exc.strerror or exc}") from exc


def run_scenario(
    scenario: Scenario,
    run_dir: Path,
    *,
    progress_stream: ProgressStream | None = None,
    plot: bool = True,
    overwrite: bool = False,
    record: bool = True,
    live_port: int | None = None,
    live_wait_s: float = 0.0,
    run_id: str | None = None,
) -> RunResult:
    """Run ``scenario`` and leave its run directory (see the module docstring). ``record=False``
    writes no bag and no figures (scenario and summary only, as sweeps run), sparing the
    recording's quarter of the loop's time. ``live_port``: serve the bag's messages to Foxglove
    on that port as they are written (``nsb_transport.live``; 0: a free port; started first, so
    a client can connect while the kernels compile), after waiting up to ``live_wait_s`` [s] for
    a client to subscribe; LiveViewError, before anything is written, if it cannot serve.
    ``run_id``: the run's id in its messages and summary (None: ``new_run_id()``)."""
    run_id = new_run_id() if run_id is None else run_id
    if live_port is None or not record:
        return _run_scenario(scenario, run_dir, progress_stream, plot, overwrite, record, None, 0.0, run_id)
    from nsb_transport.bag.types import default_typestore
    from nsb_transport.live import LiveView

    with LiveView(default_typestore(), live_port) as live:
        stream = progress_stream or sys.stderr
        stream.write(f"live view: {live.url} (Foxglove: Open connection > Foxglove WebSocket)\n")
        stream.flush()
        return _run_scenario(
            scenario, run_dir, progress_stream, plot, overwrite, record, live, live_wait_s, run_id
        )


def _run_scenario(
    scenario: Scenario,
    run_dir: Path,
    progress_stream: ProgressStream | None,
    plot: bool,
    overwrite: bool,
    record: bool,
    live: LiveView | None,
    live_wait_s: float,
    run_id: str,
) -> RunResult:
    run_dir = Path(run_dir)
    prepare_run_dir(run_dir, overwrite)
    t_setup = time.perf_counter()
    try:
        try:
            Path(run_dir, "scenario.yaml").write_text(Path(scenario.source).read_text())
        except OSError as exc:  # before the run: leave nothing behind
            shutil.rmtree(run_dir, ignore_errors=True)
            raise RunDirError(f"cannot write {run_dir / 'scenario.yaml'}: {exc.strerror or exc}") from None
        reserve_disk(run_dir)
        loop = build_loop(scenario)
        tb = loop.testbed
        metrics = run_metrics(scenario)
        setup_s = time.perf_counter() - t_setup
        compile_s = warm_up(loop, metrics)
    except KeyboardInterrupt:  # in set-up: nothing was run, leave nothing behind
        shutil.rmtree(run_dir, ignore_errors=True)
        raise RunInterruptedError("interrupted during set-up; no run directory left") from None
    loop.metrics = metrics
    progress = Progress(progress_stream or sys.stderr, None if progress_stream is None else True)
    path_length = scenario.path.length_m
    state = {"s_m": 0.0, "done": False}

    def at_path_end(status: ControllerStatus) -> bool:
        return loop.at_path_end(status.s_m, status.path_error_m)

    recorder: Recorder | None = None

    def observe(period: Period) -> None:
        if recorder is not None:
            recorder.record(period)
        if period.status is not None:
            state["s_m"] = period.status.s_m
            state["done"] = state["done"] or at_path_end(period.status)
        progress.update(period.time_s, state["s_m"] / path_length)

    error = fault = None
    complete = False
    counts: dict[str, int] = {}
    previous_sigterm = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    t_start, cpu_start = time.perf_counter(), time.process_time()
    writer = None
    try:
        try:
            with _interrupts_deferred():  # a signal now waits until the writer is open, then closes it
                writer = (
                    RunBagWriter(
                        run_dir / "bag", tb.n_vehicles, kinds=[v.kind for v in tb.vehicles], run_id=run_id
                    ).open()
                    if record
                    else None
                )
            with _live_view(writer, live, live_wait_s, progress.stream):
                recorder = Recorder(writer, scenario, loop) if writer is not None else None
                try:
                    loop.run(scenario.duration_s, observer=observe, end_when=at_path_end)
                    complete = bool(state["done"]) or not scenario.ends_at_path_end
                finally:
                    if writer is not None:  # a signal now waits until the bag is closed
                        assert recorder is not None  # made with the writer
                        with _interrupts_deferred():
                            recorder.flush()  # what the run reached, also after an error or Ctrl-C
                            counts = dict(writer.message_counts)
                            writer.set_custom_data("nsb_transport.scenario", scenario.name)
                            closing, writer = writer, None
                            closing.close(complete=complete)
        except LiveViewError:  # an OSError, but the port's, not a write's: bad input
            raise
        except OSError as exc:
            fault = fault_message(exc, f"the bag in {run_dir / 'bag'}")
            complete, counts = False, {}
            if writer is not None:  # stop it: its whole chunks stay for recover
                closing, writer = writer, None
                with contextlib.suppress(OSError):
                    closing.close(complete=False)
    except KeyboardInterrupt:
        error = "interrupted"
    except SimulationDivergedError as exc:
        error = str(exc)
    finally:
        if writer is not None:  # a Ctrl-C before the loop started
            with contextlib.suppress(OSError):
                writer.close(complete=False)
        signal.signal(signal.SIGTERM, previous_sigterm)
        progress.update(tb.time_s, state["s_m"] / path_length, force=True)
        progress.close()
    wall_s = time.perf_counter() - t_start
    cpu_s = time.process_time() - cpu_start
    summary = run_summary(
        metrics, scenario, loop, complete=complete, error=error or fault, setup_s=setup_s,
        compile_s=compile_s, wall_s=wall_s, s_m=state["s_m"], cpu_s=cpu_s, run_id=run_id,
    )  # fmt: skip
    summary["message_counts"] = counts
    with _interrupts_deferred():  # a signal now waits for the whole summary
        write_summary(run_dir, summary)
    if fault is not None:
        raise RunFaultError(f"{fault}; {close_stopped_bag(run_dir / 'bag')}" if record else fault)
    figures = []
    if plot and record and tb.time_s > 0.0:
        from nsb_transport.figures import FIG5_FILENAME, FIG6_FILENAME, plot_run

        try:
            figures = plot_run(run_dir)
        except OSError as exc:
            raise RunFaultError(fault_message(exc, f"the figures in {run_dir}")) from None
        except KeyboardInterrupt:  # the run is whole; a figure may be half drawn: none is left
            for name in (FIG5_FILENAME, FIG6_FILENAME):
                Path(run_dir, name).unlink(missing_ok=True)
            raise RunInterruptedError(
                f"interrupted while drawing the figures (the run is whole; `nsb-transport plot {run_dir}`"
                " draws them)"
            ) from None
    return RunResult(run_dir, summary, figures, complete, error)


@contextlib.contextmanager
def _live_view(
    writer: RunBagWriter | None, live: LiveView | None, wait_s: float, stream: ProgressStream
) -> Iterator[None]:
    """``live`` (None: none) fed with ``writer``'s messages while the block runs, after waiting
    up to ``wait_s`` [s] for a client to subscribe."""
    if live is not None and writer is not None:
        writer.add_sink(live)
        if wait_s > 0.0 and not live.wait_for_subscriber(wait_s):
            stream.write(f"live view: no client subscribed within {wait_s:g} s; running\n")
    yield


REBUILT_ERROR = "summary.json rebuilt from the bag by `nsb-transport recover`: the run's metrics were lost"


def rebuilt_summary(run_dir: Path) -> dict:
    """A summary.json for the run in ``run_dir`` whose process died before writing one, from its
    scenario.yaml and its (sound or recovered) bag: what ``info`` and ``plot`` need (scenario,
    vehicles, zones, scene; the bag's end as the sim time, its message counts), ``complete``
    false, ``error`` ``REBUILT_ERROR``, no checks (the metrics went with the process)."""
    import yaml

    from nsb_transport.bag.check import check_bag
    from nsb_transport.bag.types import BagError
    from nsb_transport.scenario import load_scenario

    scenario = load_scenario(run_dir / "scenario.yaml")
    check = check_bag(run_dir / "bag")
    if check.damage:
        raise BagError(f"bag {run_dir / 'bag'} is damaged ({'; '.join(check.damage)})")
    info = yaml.safe_load((run_dir / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    end_ns = info["starting_time"]["nanoseconds_since_epoch"] + info["duration"]["nanoseconds"]
    length = scenario.path.length_m
    summary = run_metrics(scenario).summary(
        complete=False,
        sim_time_s=end_ns / 1e9,
        wall_time_s=0.0,
        path_progress=math.nan,
        path_points_m=scenario.path.position(np.linspace(0.0, length, PATH_SUMMARY_POINTS)),
    )
    summary |= {"checks": {}, "passed": False, "scenario": scenario.name, "error": REBUILT_ERROR}
    summary["message_counts"] = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    return summary


def json_default(value: object) -> object:
    """``json.dumps`` default for numpy arrays and scalars."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
