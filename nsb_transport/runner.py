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
``complete: false``.
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import signal
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from nsb_transport.analysis.metrics import RunMetrics
from nsb_transport.bag.writer import MODE_ROTOR_SPEED, RunBagWriter
from nsb_transport.composition import build_loop, run_metrics, warm_up
from nsb_transport.control.controller import ControllerStatus
from nsb_transport.scenario import Scenario
from nsb_transport.sensors.lidar import LidarScan
from nsb_transport.sim.closed_loop import ClosedLoop, LoopTick
from nsb_transport.sim.testbed import SimulationDivergedError, Testbed
from nsb_transport.vehicles import xcell60_kernel as xk

PATH_MARKER_POINTS = 600  # samples of the desired path drawn in /markers
PATH_SUMMARY_POINTS = 2000  # samples of the desired path kept in summary.json for the figures
# The run has reached the end of an open path when s(t) is this close to its length and the
# payload this close to the path [m] (``reached_path_end``); the controller slows nu* to zero
# over its last metres, so s approaches the end asymptotically.
END_OF_PATH_TOLERANCE_M = 0.5


def reached_path_end(path_length_m: float, s_m: float, path_error_m: float) -> bool:
    """The payload has arrived at an open path's end: its closest point s(t) [m] within
    END_OF_PATH_TOLERANCE_M of the length and its path error [m] within it too. s alone ended
    runs with the payload blown 1.5 m off the end by a gust that came as it arrived."""
    return path_length_m - s_m < END_OF_PATH_TOLERANCE_M and path_error_m < END_OF_PATH_TOLERANCE_M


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


class RatedSample:
    """A sample due every ``period_s`` [s] of sim time from ``start_s``: due at the first time
    ``t + 1e-9 >= next``, next then advancing by one period (no drift)."""

    def __init__(self, period_s: float, start_s: float = 0.0) -> None:
        self.period_s = period_s
        self._next_s = start_s

    def due(self, t_s: float) -> bool:
        """Whether a sample is due at ``t_s`` [s]; advances if so."""
        if t_s + 1e-9 >= self._next_s:
            self._next_s += self.period_s
            return True
        return False


def run_summary(
    metrics: RunMetrics,
    scenario: Scenario,
    loop: ClosedLoop,
    *,
    complete: bool,
    error: str | None,
    setup_s: float,
    compile_s: float,
    wall_s: float,
    s_m: float,
) -> dict:
    """summary.json of a run: the metrics plus the scenario, outcome, timing and rates.
    wall_s: wall time of the loop [s], compile time excluded; s_m: the last s(t) [m]."""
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
    summary["error"] = error
    summary["setup_time_s"] = setup_s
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
    """Writes the run into the bag at the scenario's recording rates.

    Each sample is taken when the run reaches it (copies of the arrays) and written with the
    others of its block of ``block_s`` [s] of sim time: the writing code then runs over hundreds
    of messages in a row instead of a few between physics calls, ~3x cheaper per message. Within
    a block the messages of each topic are in time order. ``flush`` writes what is held; the
    runner calls it at the end of the run, also after an error or Ctrl-C.
    """

    def __init__(
        self, writer: RunBagWriter, scenario: Scenario, testbed: Testbed, block_s: float = RECORD_BLOCK_S
    ) -> None:
        self.writer = writer
        self.testbed = testbed
        rec = scenario.record
        self._state_due = RatedSample(1.0 / rec.states_hz)
        self._viewer_due = RatedSample(1.0 / rec.viewer_hz)
        self._marker_due = RatedSample(1.0 / rec.markers_hz)
        self.scan_period_s = 1.0 / rec.scans_hz
        self._next_scan_s = 0.0
        self._scan_stamp_s = -math.inf
        path = scenario.path
        s = np.linspace(0.0, path.length_m, PATH_MARKER_POINTS)
        self._path_points = path.position(s)
        self._boxes = scenario.world.boxes
        self._cylinders = scenario.world.cylinders
        self._payload_edge_m = scenario.cables.payload.edge_m
        self._static_written = False
        self._flush_due = RatedSample(block_s, start_s=block_s)
        self._ticks: list[tuple[float, np.ndarray, ControllerStatus]] = []
        self._samples: list[tuple] = []
        self._scans: list[tuple[int, LidarScan]] = []
        self._markers: list[tuple] = []

    def record(self, tick: LoopTick, loop: ClosedLoop) -> None:
        """Take what is due after this tick: its commands (stamped with the tick's time) and the
        state the tick's physics step reached (stamped with the testbed's time); write the
        block once it is complete."""
        tb = self.testbed
        if tick.status is not None:
            self._ticks.append((tick.time_s, tick.v_c, tick.status))
        t = tb.time_s
        if self._state_due.due(t):
            euler = tb.euler_ned()  # roll, pitch, yaw of the model (NED/FRD)
            norm = tb.cable_force_norm_n()
            self._samples.append(
                (
                    t,
                    self._viewer_due.due(t),
                    tb.position_enu(),
                    tb.velocity_enu(),
                    tb.attitude_enu(),
                    tb.body_rates_flu(),
                    tb.rotor_speed_rad_s(),
                    tb.heli_states[:, (xk.I_A1, xk.I_B1)],
                    # As VehicleState: FLU pitch (the FRD one, sign turned), ENU yaw.
                    np.column_stack((euler[:, 0], -euler[:, 1], tb.yaw_enu())),
                    tb.cable_force_enu.copy(),
                    norm,
                    loop.status.filtered_force_n.copy() if loop.status is not None else norm,
                    # The servo commands in force are those of the last adaptation tick.
                    t - loop.adaptation_period_s,
                    tb.servo_cmd.copy(),
                    tb.payload_position_enu(),
                    tb.payload_velocity_enu(),
                )
            )
        scans = tb.latest_scans
        if scans and scans[0].stamp_s > self._scan_stamp_s and t + 1e-9 >= self._next_scan_s:
            self._scan_stamp_s = scans[0].stamp_s
            self._next_scan_s = t + self.scan_period_s
            self._scans += enumerate(scans, start=1)
        if tb.cables is not None and self._marker_due.due(t):
            self._markers.append((t, self._cable_chains(), tb.payload_position_enu()))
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
                for t, chains, payload in self._markers:
                    static = not self._static_written
                    w.write_markers(
                        t,
                        chains,
                        payload,
                        self._payload_edge_m,
                        self._path_points if static else None,
                        self._boxes if static else None,
                        self._cylinders if static else None,
                    )
                    self._static_written = True
            finally:  # held samples are written once, whatever happens
                self._ticks.clear()
                self._samples.clear()
                self._scans.clear()
                self._markers.clear()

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
        if not self._samples:
            return
        columns = (np.array(column) for column in zip(*self._samples, strict=True))
        t, viewer, pos, vel, quat, rates, rotor, flaps, euler, force, norm, filtered, *rest = columns
        servo_t, servo, payload_pos, payload_vel = rest
        for time_s in t.tolist():
            w.write_clock(time_s)
        w.write_helicopter_states(t, pos, vel, quat, rates, rotor, flaps[..., 0], flaps[..., 1], euler)
        w.write_cable_forces(t, force, norm, filtered, wrench=False)
        w.write_servo_cmds(servo_t, servo, MODE_ROTOR_SPEED)
        if viewer.any():
            w.write_cable_forces(t[viewer], force[viewer], norm[viewer], filtered[viewer], reading=False)
            w.write_vehicle_states(t[viewer], pos[viewer], quat[viewer], vel[viewer], rates[viewer])
        if self.testbed.cables is not None:
            w.write_payload_state(t, payload_pos, payload_vel)

    def _cable_chains(self) -> np.ndarray:
        tb = self.testbed
        c = tb.cables
        joints = tb.joint_position_enu()[:, None, :]
        payload = np.broadcast_to(c.payload_pos_enu, (tb.n_vehicles, 1, 3))
        return np.concatenate((joints, c.mass_pos_enu, payload), axis=1)


class Progress:
    """One-line progress bar on a terminal (sim time, real-time factor, path progress); silent
    when the stream is not a tty."""

    def __init__(self, stream: TextIO, enabled: bool | None = None) -> None:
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


@contextlib.contextmanager
def _interrupts_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM inside the block are held and raised (KeyboardInterrupt) at its end."""
    caught: list[int] = []
    previous = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum)) for sig in INTERRUPTS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if caught:
        raise KeyboardInterrupt


class RunDirError(FileExistsError):
    """The run directory cannot be used: it exists, is a file, or cannot be created."""


def prepare_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Create the empty run directory ``run_dir``; an existing directory is replaced only with
    ``overwrite``, an existing file never. RunDirError names the problem."""
    if run_dir.exists() or run_dir.is_symlink():
        if not run_dir.is_dir():
            raise RunDirError(f"run directory {run_dir} exists and is not a directory (use another name)")
        if not overwrite:
            raise RunDirError(f"run directory {run_dir} exists (use another name or --overwrite)")
        shutil.rmtree(run_dir)
    try:
        run_dir.mkdir(parents=True)
    except OSError as exc:
        raise RunDirError(f"cannot create run directory {run_dir}: {exc.strerror or exc}") from exc


def run_scenario(
    scenario: Scenario,
    run_dir: Path,
    *,
    progress_stream: TextIO | None = None,
    plot: bool = True,
    overwrite: bool = False,
    record: bool = True,
) -> RunResult:
    """Run ``scenario`` and leave its run directory (see the module docstring). ``record=False``
    writes no bag and no figures (scenario and summary only, as sweeps run), sparing the
    recording's quarter of the loop's time."""
    run_dir = Path(run_dir)
    prepare_run_dir(run_dir, overwrite)
    Path(run_dir, "scenario.yaml").write_text(Path(scenario.source).read_text())

    t_setup = time.perf_counter()
    loop = build_loop(scenario)
    tb = loop.testbed
    metrics = run_metrics(scenario)
    setup_s = time.perf_counter() - t_setup
    compile_s = warm_up(loop, metrics)
    progress = Progress(progress_stream or sys.stderr, None if progress_stream is None else True)
    path_length = scenario.path.length_m
    physics_sample_s = 1.0 / scenario.record.states_hz
    physics_due = RatedSample(physics_sample_s)
    state = {"s_m": 0.0, "done": False}

    def at_path_end(status: ControllerStatus) -> bool:
        return scenario.ends_at_path_end and reached_path_end(path_length, status.s_m, status.path_error_m)

    recorder: Recorder | None = None

    def observe(tick: LoopTick) -> None:
        if recorder is not None:
            recorder.record(tick, loop)
        if tick.status is not None:
            metrics.on_controller(tick.time_s, tick.status)
            metrics.on_command(tick.time_s, tick.v_c)
            state["s_m"] = tick.status.s_m
            state["done"] = state["done"] or at_path_end(tick.status)
        if physics_due.due(tb.time_s):
            cable = tb.cables.mass_pos_enu if tb.cables is not None else None
            metrics.on_physics(
                tb.time_s, tb.position_enu(), cable, tb.payload_position_enu(), tb.cable_force_norm_n()
            )
        progress.update(tick.time_s, state["s_m"] / path_length)

    error = None
    complete = False
    counts: dict[str, int] = {}
    previous_sigterm = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    t_start = time.perf_counter()
    try:
        with RunBagWriter(run_dir / "bag", tb.n_vehicles) if record else contextlib.nullcontext() as writer:
            recorder = Recorder(writer, scenario, tb) if writer is not None else None
            try:
                loop.run(
                    scenario.duration_s,
                    observer=observe,
                    end_when=at_path_end if scenario.ends_at_path_end else None,
                    sample_period_s=physics_sample_s,
                )
                complete = state["done"] or not scenario.ends_at_path_end
            finally:
                if writer is not None:
                    recorder.flush()  # what the run reached, also after an error or Ctrl-C
                    counts = dict(writer.message_counts)
                    writer.set_custom_data("nsb_transport.scenario", scenario.name)
                    writer.close(complete=complete)
    except KeyboardInterrupt:
        error = "interrupted"
    except SimulationDivergedError as exc:
        error = str(exc)
    finally:
        signal.signal(signal.SIGTERM, previous_sigterm)
        progress.update(tb.time_s, state["s_m"] / path_length, force=True)
        progress.close()
    wall_s = time.perf_counter() - t_start
    summary = run_summary(
        metrics, scenario, loop, complete=complete, error=error, setup_s=setup_s,
        compile_s=compile_s, wall_s=wall_s, s_m=state["s_m"],
    )  # fmt: skip
    summary["message_counts"] = counts
    Path(run_dir, "summary.json").write_text(
        json.dumps(summary, indent=2, default=json_default, allow_nan=False)
    )
    figures = []
    if plot and record and tb.time_s > 0.0:
        from nsb_transport.analysis.figures import plot_run

        figures = plot_run(run_dir)
    return RunResult(run_dir, summary, figures, complete, error)


def json_default(value: object) -> object:
    """``json.dumps`` default for numpy arrays and scalars."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
