"""Benchmark of the physics testbed: real-time factor of n helicopters at hover trim carrying the
payload on n cables of M masses, with the LiDAR at its default rate, on one core.

    nsb-transport-bench [--sim-seconds 20] [--quick] [--kind xcell60|quadrotor]
    nsb-transport-bench --runner [SCENARIO] [--cold] [--no-bag]

``--kind`` picks the vehicle kind of the fleet (``BENCH_PAYLOAD_KG``: the payload each kind's
paper scenario carries). ``--runner`` times the embedded runner instead: ``nsb-transport run
SCENARIO`` (default the paper's, bag included, figures not drawn; ``--no-bag``: no bag either,
as sweeps run) in a child process on the same single core, with the numba cache as it is
("warm") and, with ``--cold``, first from an empty cache as on a fresh clone (a temporary
NUMBA_CACHE_DIR).

The paper's configuration is 4 vehicles x 39 masses; the scaling rows vary the vehicles
(2, 4, 8) at 39 masses and the masses per cable (10, 39, 80) at 4 vehicles. The servo commands
are held at trim: an uncontrolled helicopter slowly leaves hover, so each run restarts from the
trimmed state every ``--segment-seconds``; the cost of a step does not depend on where the
vehicles are.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nsb_transport.cables.cable_params import CableParams, CableSystemParams, PayloadParams
from nsb_transport.commands import run_command
from nsb_transport.control.objectives import Formation
from nsb_transport.sensors.lidar import LidarParams
from nsb_transport.sim.testbed import Testbed
from nsb_transport.vehicles.fleet import Vehicle
from nsb_transport.vehicles.registry import KIND_MODULES

FORMATION_ALTITUDE_M = 15.0
PAPER_SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "paper.yaml"
DESCRIPTION = __doc__.split("\n\n")[0]
TARGET_RTF = 20.0  # target of the testbed's paper configuration
# Issue 12's targets for the embedded runner on one core: with the bag written, and without.
RUNNER_TARGET_RTF = 40.0
RUNNER_NO_BAG_TARGET_RTF = 60.0
# Payload [kg] of the testbed rows per vehicle kind: what the kind's paper scenario carries
# (scenarios/paper.yaml, scenarios/paper_quadrotors.yaml: four X500s lift a third of 4.5 kg).
BENCH_PAYLOAD_KG = {"xcell60": 4.5, "quadrotor": 1.2}
FORMATION_RADIUS_M = 2.0 * math.sqrt(2.0)


def regular_polygon(n: int, side_m: float, altitude_m: float) -> np.ndarray:
    """Vertices (n, 3) [m, ENU] of a regular polygon with sides of side_m [m] at altitude_m [m]
    (two vehicles: side_m apart; one: the origin)."""
    if n == 1:
        return np.array([[0.0, 0.0, altitude_m]])
    offsets = Formation.regular_polygon(n, side_m, math.pi / n).offsets_m(0.0)
    return np.column_stack((offsets, np.full(n, altitude_m)))


@dataclass(frozen=True)
class BenchResult:
    """One benchmark row: the configuration and its measured cost."""

    kind: str
    n_vehicles: int
    n_masses: int
    cable_substeps: int
    sim_s: float
    wall_s: float
    setup_s: float
    cpu_s: float  # this process's CPU time over the timed steps [s]: the cost on a shared machine

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_s / self.wall_s

    @property
    def us_per_step(self) -> float:
        """Wall-clock microseconds per 1 ms physics step."""
        return self.wall_s / (self.sim_s / 0.001) * 1e6

    @property
    def cpu_us_per_step(self) -> float:
        """CPU microseconds per 1 ms physics step."""
        return self.cpu_s / (self.sim_s / 0.001) * 1e6


def bench_testbed(n_vehicles: int, n_masses: int, kind: str = "xcell60") -> Testbed:
    """n vehicles of ``kind`` at hover trim on the circle of the paper's 4 m square
    (circumradius 2 sqrt 2 m) carrying the kind's ``BENCH_PAYLOAD_KG`` on cables of n_masses,
    with the LiDAR at its default rate."""
    side_m = 2.0 * FORMATION_RADIUS_M * math.sin(math.pi / n_vehicles)
    return Testbed.hovering(
        regular_polygon(n_vehicles, side_m, FORMATION_ALTITUDE_M),
        vehicles=[Vehicle(kind) for _ in range(n_vehicles)],
        cables=CableSystemParams(
            cable=CableParams(n_masses=n_masses), payload=PayloadParams(mass_kg=BENCH_PAYLOAD_KG[kind])
        ),
        lidar=LidarParams(),
    )


def run_config(
    n_vehicles: int,
    n_masses: int,
    sim_s: float,
    segment_s: float,
    chunk_steps: int = 2,
    kind: str = "xcell60",
) -> BenchResult:
    """Time ``sim_s`` [s] of simulated hover for one configuration (``bench_testbed``),
    ``chunk_steps`` physics steps per ``Testbed.step`` call (2: as a 500 Hz adaptation stage in
    Python drives it)."""
    t0 = time.perf_counter()
    testbed = bench_testbed(n_vehicles, n_masses, kind)
    initial = _snapshot(testbed)
    testbed.step(n_steps=2)  # compile (or load from the cache) before timing
    setup_s = time.perf_counter() - t0
    steps_per_segment = max(1, round(segment_s / testbed.params.physics_step_s))
    chunk = chunk_steps
    total_steps = round(sim_s / testbed.params.physics_step_s)
    done = 0
    wall = 0.0
    cpu = 0.0
    while done < total_steps:
        _restore(testbed, initial)
        t_start, cpu_start = time.perf_counter(), time.process_time()
        seg_done = 0
        while seg_done < steps_per_segment and done < total_steps:
            testbed.step(n_steps=chunk)
            seg_done += chunk
            done += chunk
        wall += time.perf_counter() - t_start
        cpu += time.process_time() - cpu_start
    return BenchResult(
        kind,
        n_vehicles,
        n_masses,
        testbed._substeps,
        done * testbed.params.physics_step_s,
        wall,
        setup_s,
        cpu,
    )


def _snapshot(testbed: Testbed) -> tuple:
    c = testbed.cables
    assert c is not None  # the benchmark's testbed carries a payload
    return (
        testbed.states.copy(),
        testbed.cable_force_enu.copy(),
        c.mass_pos_enu.copy(),
        c.mass_vel_enu.copy(),
        c.payload_pos_enu.copy(),
        c.payload_vel_enu.copy(),
    )


def _restore(testbed: Testbed, snap: tuple) -> None:
    c = testbed.cables
    assert c is not None  # as in _snapshot
    for target, value in zip(
        (
            testbed.states,
            testbed.cable_force_enu,
            c.mass_pos_enu,
            c.mass_vel_enu,
            c.payload_pos_enu,
            c.payload_vel_enu,
        ),
        snap,
        strict=True,
    ):
        target[...] = value


@dataclass(frozen=True)
class RunnerResult:
    """One timed ``nsb-transport run``: its summary's timing and the whole command's wall time."""

    cache: str  # "warm" or "cold"
    bag_messages: int  # messages the run recorded (0 with no bag)
    sim_s: float
    loop_rtf: float  # simulated time / loop wall time, compile excluded
    loop_cpu_rtf: float  # simulated time / the loop's CPU time
    rtf_with_compile: float  # simulated time / (loop + kernel warm-up)
    command_wall_s: float  # the whole command: start-up, set-up, compile, run, bag, summary
    command_cpu_s: float  # its CPU time (user + system) [s]
    passed: bool


def run_runner(scenario: Path, cold: bool, bag: bool = True) -> RunnerResult:
    """Run the embedded runner on ``scenario`` in a child process (inheriting this process's
    CPU affinity); ``cold`` gives it an empty numba cache, ``bag`` False runs it with
    ``--no-bag``."""
    with tempfile.TemporaryDirectory(prefix="nsb-bench-run-") as tmp:
        env = dict(os.environ)
        if cold:
            env["NUMBA_CACHE_DIR"] = str(Path(tmp, "numba-cache"))
        out = Path(tmp, "run")
        command = [sys.executable, "-m", "nsb_transport.cli", "run", str(scenario), "--out", str(out)]
        t0, usage = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
        output = "--no-plot" if bag else "--no-bag"
        done = subprocess.run([*command, "--quiet", output], env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = after.ru_utime - usage.ru_utime + after.ru_stime - usage.ru_stime
        summary_path = out / "summary.json"
        if not summary_path.exists():
            raise RuntimeError(f"nsb-transport run failed (exit {done.returncode}): {done.stderr.strip()}")
        summary = json.loads(summary_path.read_text())
    return RunnerResult(
        "cold" if cold else "warm",
        sum(summary.get("message_counts", {}).values()),
        summary["sim_time_s"],
        summary["real_time_factor_excluding_compile"],
        summary["sim_time_s"] / summary["loop_cpu_time_s"],
        summary["real_time_factor"],
        wall,
        cpu,
        bool(summary.get("passed")),
    )


def _runner_bench(scenario: Path, cold: bool, bag: bool, cpu: int) -> int:
    recording = "bag written, no figures" if bag else "no bag"
    print(f"nsb_transport embedded-runner benchmark: {scenario}, {recording}, one core (cpu {cpu})")
    columns = ("cache", "sim [s]", "loop RTF", "CPU RTF", "RTF+compile", "command [s]", "CPU [s]", "checks")
    print(" ".join(f"{c:>11}" for c in columns))
    results = []
    for cache_cold in (True, False) if cold else (False,):
        r = run_runner(scenario, cache_cold, bag)
        results.append(r)
        print(
            f"{r.cache:>11} {r.sim_s:>11.1f} {r.loop_rtf:>10.1f}x {r.loop_cpu_rtf:>10.1f}x "
            f"{r.rtf_with_compile:>10.1f}x {r.command_wall_s:>11.1f} {r.command_cpu_s:>11.1f} "
            f"{'passed' if r.passed else 'missed':>11}",
            flush=True,
        )
    warm = results[-1]
    target = RUNNER_TARGET_RTF if bag else RUNNER_NO_BAG_TARGET_RTF
    if warm.loop_rtf < target:
        print(f"embedded runner below the {target:g}x target: {warm.loop_rtf:.1f}x", file=sys.stderr)
        return 1
    return 0


def _positive(kind: Callable[[str], float]) -> Callable[[str], float]:
    """An argparse type: ``kind(text)``, which must be > 0."""

    def parse(text: str) -> float:
        value = kind(text)
        if not value > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its "invalid ... value" error
    return parse


def _scenario_file(text: str) -> Path:
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"no scenario file {path}")
    return path


def _allowed_cpu(text: str) -> int:
    try:
        cpu = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a core number: {text!r}") from None
    allowed = sorted(os.sched_getaffinity(0))
    if cpu not in allowed:
        raise argparse.ArgumentTypeError(f"core {cpu} is not one this process may use: {allowed}")
    return cpu


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The benchmark's options, for ``nsb-transport-bench`` and ``nsb-transport bench``."""
    parser.add_argument(
        "--sim-seconds", type=_positive(float), default=20.0, help="simulated time per row [s]"
    )
    parser.add_argument(
        "--segment-seconds", type=_positive(float), default=5.0, help="restart from trim this often [s]"
    )
    parser.add_argument("--quick", action="store_true", help="only the paper's configuration")
    parser.add_argument(
        "--chunk-steps",
        type=_positive(int),
        default=2,
        help="physics steps per call: 2 as a 500 Hz Python adaptation stage drives it (default), "
        "larger as the embedded runner's fused segments do",
    )
    parser.add_argument(
        "--cpu", type=_allowed_cpu, default=None, help="pin to this core (default: the first allowed)"
    )
    parser.add_argument(
        "--runner",
        nargs="?",
        const=PAPER_SCENARIO,
        type=_scenario_file,
        metavar="SCENARIO",
        help="time the embedded runner on SCENARIO (default: scenarios/paper.yaml) instead",
    )
    parser.add_argument(
        "--cold", action="store_true", help="with --runner: also a run from an empty numba cache"
    )
    parser.add_argument("--no-bag", action="store_true", help="with --runner: write no bag (as sweeps run)")
    parser.add_argument(
        "--kind",
        choices=tuple(KIND_MODULES),
        default="xcell60",
        help="vehicle kind of the testbed rows (default xcell60)",
    )


def main(argv: list[str] | None = None) -> int:
    """``nsb-transport-bench``: run the benchmark and print its table; exit status 0, or 1 if the
    paper's configuration misses its real-time target (testbed 20x; runner 40x, 60x with no
    bag; 2: bad arguments)."""
    parser = argparse.ArgumentParser(prog="nsb-transport-bench", description=DESCRIPTION)
    add_arguments(parser)
    return run_command(lambda: run(parser.parse_args(argv)))


def run(args: argparse.Namespace) -> int:
    """The benchmark of the parsed ``args`` (``add_arguments``)."""
    cpu = min(os.sched_getaffinity(0)) if args.cpu is None else args.cpu
    os.sched_setaffinity(0, {cpu})
    if args.runner is not None:
        return _runner_bench(args.runner, args.cold, not args.no_bag, cpu)
    configs = [(4, 39)] if args.quick else [(4, 39), (2, 39), (8, 39), (4, 10), (4, 80)]
    print(
        f"nsb_transport testbed benchmark: {args.kind}, hover at trim, LiDAR {LidarParams().rate_hz:g} Hz, "
        f"{args.chunk_steps} physics steps per call, one core (cpu {cpu})"
    )
    columns = ("vehicles", "masses", "substeps", "sim [s]", "wall [s]", "us/step", "RTF", "CPU us", "CPU RTF")
    print(" ".join(f"{c:>8}" for c in columns))
    results = []
    for n_vehicles, n_masses in configs:
        r = run_config(
            n_vehicles, n_masses, args.sim_seconds, args.segment_seconds, args.chunk_steps, args.kind
        )
        results.append(r)
        print(
            f"{r.n_vehicles:>8} {r.n_masses:>6} {r.cable_substeps:>8} {r.sim_s:>8.1f} {r.wall_s:>8.2f} "
            f"{r.us_per_step:>8.1f} {r.real_time_factor:>7.1f}x {r.cpu_us_per_step:>8.1f} "
            f"{r.sim_s / r.cpu_s:>7.1f}x",
            flush=True,
        )
    paper = results[0]
    print(f"set-up incl. trim, equilibrium and compile/cache load: {paper.setup_s:.2f} s")
    if paper.real_time_factor < TARGET_RTF:
        print(
            f"paper configuration below the {TARGET_RTF:g}x target: {paper.real_time_factor:.1f}x",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
