"""The ``nsb-transport`` command.

    nsb-transport run SCENARIO [--out RUN_DIR]   run a scenario in one process (embedded)
    nsb-transport plot RUN_DIR                   (re)draw Fig. 5 and Fig. 6 of a run
    nsb-transport info RUN_DIR                   what a run directory holds and its metrics
    nsb-transport recover RUN_DIR                rebuild a bag whose writer was killed (and a
                                                 missing summary.json, without metrics)
    nsb-transport bench [--runner [SCENARIO]]    the testbed (or embedded-runner) benchmark
    nsb-transport launch SCENARIO                run it as a ROS 2 node graph (nsb_ros)
    nsb-transport replay RUN_DIR                 publish a recorded run's topics (nsb_ros)
    nsb-transport sweep FAMILY                   Monte-Carlo runs of a scenario family

Exit status: 0 done (and, for ``run``, every applicable check passed; a check the run gives
nothing to judge is "not applicable" and counts for nothing); 1 a run that completed but failed a
check; 2 bad input (scenario file, run directory, arguments); 3 the simulation diverged; 130
interrupted; 141 the reader of stdout went away (``| head``), without a traceback. ``info``
exits 1 when the bag is damaged (it says what is damaged); a write that fails (disk full,
permissions) exits 1 with one line (2 if found before the run starts).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
from collections.abc import Callable, Iterator
from datetime import datetime
from functools import partial
from importlib.metadata import entry_points
from pathlib import Path

from nsb_transport.commands import (
    COMMAND_GROUP,
    EXIT_BAD_INPUT,
    EXIT_CHECKS_FAILED,
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    add_live_arguments,
    run_command,
)


def _default_run_dir(scenario_path: Path) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("bags") / f"{scenario_path.stem}-{stamp}"


def _cmd_run(args: argparse.Namespace) -> int:
    from nsb_transport.live import LiveViewError
    from nsb_transport.runner import RunFaultError, RunInterruptedError, run_scenario
    from nsb_transport.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"nsb-transport: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.no_bag and args.live:
        print("nsb-transport: --live serves the bag's messages; it cannot run with --no-bag", file=sys.stderr)
        return EXIT_BAD_INPUT
    run_dir = Path(args.out) if args.out else _default_run_dir(Path(args.scenario))
    try:
        with _sigterm_interrupts():
            result = run_scenario(
                scenario,
                run_dir,
                progress_stream=None if not args.quiet else _Null(),
                plot=not args.no_plot,
                overwrite=args.overwrite,
                record=not args.no_bag,
                live_port=args.live_port if args.live else None,
                live_wait_s=args.live_wait,
            )
    except RunInterruptedError as exc:
        print(f"nsb-transport: {exc}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (FileExistsError, LiveViewError) as exc:
        print(f"nsb-transport: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RunFaultError as exc:
        print(f"nsb-transport: {exc}", file=sys.stderr)
        return EXIT_CHECKS_FAILED
    _print_summary(result.summary, run_dir)
    for figure in result.figures:
        print(f"figure: {figure}")
    if result.error == "interrupted":
        print(
            "nsb-transport: interrupted; the bag is readable and the summary is marked incomplete",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if result.error is not None:
        print(f"nsb-transport: {result.error}", file=sys.stderr)
        return EXIT_DIVERGED
    from nsb_transport.analysis.metrics import failed_checks

    # Only the applicable checks count: a not-applicable one never fails a run.
    return EXIT_CHECKS_FAILED if failed_checks(result.summary) else EXIT_OK


@contextlib.contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt as Ctrl-C does, in every phase of a run."""

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class _Null:
    def write(self, text: str) -> None:
        pass

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def _load_summary(run_dir: Path) -> dict:
    path = run_dir / "summary.json"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a run directory: {path.name} is missing")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc


def _print_summary(summary: dict, run_dir: Path) -> None:
    print(f"run directory: {run_dir}")
    status = "complete" if summary.get("complete") else "INCOMPLETE"
    sim = summary.get("sim_time_s") or 0.0
    rtf = summary.get("real_time_factor")
    speed = "?" if rtf is None else f"{rtf:.1f}"
    print(f"scenario {summary.get('scenario', '?')}: {status}, {sim:.1f} s simulated, {speed}x real time")
    if summary.get("error"):
        print(f"  ended by: {summary['error']}")
    marks = {"passed": "ok  ", "failed": "FAIL", "not_applicable": "n/a "}
    for name, check in summary.get("checks", {}).items():
        # A summary written before checks had a status has only "passed".
        status = check.get("status") or ("passed" if check.get("passed") else "failed")
        if status == "not_applicable":
            print(f"  [{marks[status]}] {name}: {check.get('reason')}")
        else:
            note = f"; {check['reason']}" if check.get("reason") else ""
            value, threshold = check.get("value"), check.get("threshold")
            print(f"  [{marks[status]}] {name}: {value} (threshold {threshold}{note})")


def _cmd_plot(args: argparse.Namespace) -> int:
    from nsb_transport.bag.types import BagError
    from nsb_transport.figures import plot_run

    run_dir = Path(args.run_dir)
    try:
        _load_summary(run_dir)
        figures = plot_run(run_dir)
    except (FileNotFoundError, ValueError, BagError) as exc:
        print(f"nsb-transport: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    for figure in figures:
        print(f"figure: {figure}")
    return EXIT_OK


def _cmd_info(args: argparse.Namespace) -> int:
    from nsb_transport.bag.check import RECOVERED_KEY, check_bag
    from nsb_transport.bag.reader import read_run
    from nsb_transport.bag.types import BagError

    run_dir = Path(args.run_dir)
    bag_dir = run_dir / "bag"
    try:
        check = check_bag(bag_dir) if bag_dir.is_dir() else None
        if check is None or (run_dir / "summary.json").exists():
            summary = _load_summary(run_dir)
        else:
            summary = {}
            print(f"run directory: {run_dir}: summary.json missing (the run did not end normally)")
        if check is not None and check.damage:
            print(
                f"bag: {bag_dir} is DAMAGED ({check.chunks} whole chunks, {check.crc_checked} CRC-checked):"
            )
            for damage in check.damage:
                print(f"  {damage}")
            print(f"  `nsb-transport recover {run_dir}` rebuilds the bag from its whole chunks")
            if summary:
                _print_summary(summary, run_dir)
            return EXIT_CHECKS_FAILED
        bag = read_run(bag_dir, topics=["/clock"])
    except (FileNotFoundError, ValueError, BagError) as exc:
        print(f"nsb-transport: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if summary:
        _print_summary(summary, run_dir)
    start_s, duration_s = bag.start_ns / 1e9, bag.duration_ns / 1e9
    state = ("complete" if bag.complete else "incomplete") + (
        "; recovered" if RECOVERED_KEY in bag.custom_data else ""
    )
    print(
        f"bag: {bag_dir} ({state}),"
        f" {duration_s:.3f} s of sim time, t = {start_s:.3f} .. {start_s + duration_s:.3f} s"
    )
    assert check is not None  # read_run found the bag
    print(f"  sound: {check.chunks} chunks, {check.crc_checked} of them with a matching CRC")
    for topic, count in sorted(summary.get("message_counts", {}).items()):
        print(f"  {topic}: {count} messages")
    if args.json:
        print(json.dumps(summary, indent=2))
    return EXIT_OK


def _cmd_recover(args: argparse.Namespace) -> int:
    from nsb_transport.bag.check import recover_bag
    from nsb_transport.bag.types import BagError
    from nsb_transport.runner import RunFaultError, rebuilt_summary, write_summary
    from nsb_transport.scenario import ScenarioError

    run_dir = Path(args.run_dir)
    in_run_dir = (run_dir / "bag").is_dir()
    bag_dir = run_dir / "bag" if in_run_dir else run_dir
    try:
        recovery = recover_bag(bag_dir)
        if recovery.damage:
            for damage in recovery.damage:
                print(f"damaged: {damage}")
            print(
                f"recovered: {bag_dir}: {recovery.messages} messages on {recovery.topics} topics from its"
                " whole chunks, index and metadata.yaml rebuilt (marked incomplete)"
            )
        else:
            print(f"bag: {bag_dir} is sound; nothing to recover")
        if in_run_dir and not (run_dir / "summary.json").exists() and (run_dir / "scenario.yaml").is_file():
            write_summary(run_dir, rebuilt_summary(run_dir))
            print(f"rebuilt: {run_dir / 'summary.json'} from scenario.yaml and the bag (no metrics)")
    except RunFaultError as exc:
        print(f"nsb-transport: {exc}", file=sys.stderr)
        return EXIT_CHECKS_FAILED
    except OSError as exc:
        print(f"nsb-transport: cannot recover {bag_dir}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_CHECKS_FAILED
    except (BagError, ScenarioError) as exc:
        print(f"nsb-transport: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``nsb-transport`` (sub-commands run, plot, info, bench)."""
    parser = argparse.ArgumentParser(
        prog="nsb-transport",
        description="Null-space-based cooperative payload transport with several rotorcraft.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a scenario in one process (embedded runner)")
    run.add_argument("scenario", help="scenario YAML file (see scenarios/README.md)")
    run.add_argument("--out", help="run directory to create (default: bags/<scenario>-<date>)")
    run.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    run.add_argument("--no-plot", action="store_true", help="skip the figures")
    run.add_argument(
        "--no-bag",
        action="store_true",
        help="write no bag and no figures, only scenario.yaml and summary.json (as sweeps run)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    add_live_arguments(run, wait=True)
    run.set_defaults(func=_cmd_run)

    plot = sub.add_parser("plot", help="draw Fig. 5 and Fig. 6 from a run directory")
    plot.add_argument("run_dir", help="run directory written by `run`")
    plot.set_defaults(func=_cmd_plot)

    info = sub.add_parser("info", help="summarise a run directory")
    info.add_argument("run_dir", help="run directory written by `run`")
    info.add_argument("--json", action="store_true", help="also print summary.json")
    info.set_defaults(func=_cmd_info)

    recover = sub.add_parser(
        "recover", help="rebuild the index and metadata.yaml of a bag whose writer was killed"
    )
    recover.add_argument("run_dir", help="run directory (or bag directory) to repair")
    recover.set_defaults(func=_cmd_recover)

    _add_entry_point_commands(sub)

    from nsb_transport.sweep import command as sweep_command  # light: heavy imports in run()

    sweep = sub.add_parser("sweep", help="Monte-Carlo runs of a scenario family (scenarios/sweeps/)")
    sweep_command.add_arguments(sweep)
    sweep.set_defaults(func=sweep_command.run)

    from nsb_transport import bench as bench_command

    bench = sub.add_parser(
        "bench",
        help="benchmark of the physics testbed or the embedded runner",
        description=bench_command.DESCRIPTION,
    )
    bench_command.add_arguments(bench)
    bench.set_defaults(func=bench_command.run)
    return parser


def _add_entry_point_commands(sub: argparse._SubParsersAction) -> None:
    """The sub-commands other packages declare in the entry-point group ``COMMAND_GROUP`` (the ROS
    2 tools of nsb_ros: this library imports no ROS). One whose module cannot be imported here
    (no ROS 2 packages) is still listed; running it says so in one line."""
    for entry in sorted(entry_points(group=COMMAND_GROUP), key=lambda e: e.name):
        try:
            module = entry.load()
        except ImportError as exc:
            command = sub.add_parser(entry.name, help=f"needs the ROS 2 packages ({exc})")
            command.add_argument("arguments", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
            command.set_defaults(func=partial(_missing_packages, entry.name, exc))
            continue
        command = sub.add_parser(entry.name, help=module.HELP)
        module.add_arguments(command)
        command.set_defaults(func=partial(_run_entry_point_command, entry.name, module.run))


def _missing_packages(name: str, exc: ImportError, args: argparse.Namespace) -> int:
    print(f"nsb-transport: {name} needs the ROS 2 packages (rclpy and the messages): {exc}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _run_entry_point_command(
    name: str, run: Callable[[argparse.Namespace], int], args: argparse.Namespace
) -> int:
    """``run(args)``; a ROS package it imports only when it needs it (replay without --live) and
    that is missing ends it as one whose module is missing."""
    try:
        return run(args)
    except ModuleNotFoundError as exc:
        return _missing_packages(name, exc, args)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``nsb-transport``."""

    def command() -> int:
        args = build_parser().parse_args(argv)
        return args.func(args)

    return run_command(command)


if __name__ == "__main__":
    sys.exit(main())
