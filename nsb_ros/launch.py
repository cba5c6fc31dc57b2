"""``nsb-transport launch SCENARIO``: the node graph as separate processes, recorded, with the run
directory of the embedded runner.

Processes: ``sim_node``, ``controller_node``, one ``adaptation_node`` per vehicle (namespace
/uav{i}; or all of them in one process with ``--compose-adaptation``); the recorder node (bag
``RUN_DIR/bag``) runs in the simulator's process, or with ``--separate-recorder`` as its own
``recorder_node`` process. In the simulator's process it costs ~0.3 ms of CPU per 2 ms period
instead of ~0.8 ms (paper scenario, measured): the simulator's messages reach it without crossing
processes, each command crosses once for the simulator and the recorder, and it takes its
messages while the simulator waits for the answers. The simulator waits until every other node
has subscribed what it needs (and the recorder every topic), runs the scenario, writes
``RUN_DIR/summary.json`` (and closes the bag) and exits; then the others get SIGINT (a separate
recorder finalises the bag) and the figures are drawn. Ctrl-C stops the simulator first the same
way (summary with ``complete: false``), then the rest.

A separate recorder runs at niceness ``--recorder-nice`` (10): it is on no critical path and
catches up from its subscriptions' queues, so on a small machine the cores go first to the
lockstep chain simulator -> adaptation -> simulator. ``--benchmark`` runs the graph several times instead of
once and prints the lockstep real-time factor (separate and composed adaptation nodes) and the
real-time mode's state -> servo latency and missed deadlines (``benchmark``).

DDS isolation: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless ``--discovery-range`` says
otherwise, and ``ROS_DOMAIN_ID`` from ``--domain-id`` (default: the environment's, else 0).
This module imports no ROS: the nodes run in their own processes.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from nsb_transport.cli import EXIT_BAD_INPUT, EXIT_CHECKS_FAILED, EXIT_DIVERGED, EXIT_INTERRUPTED, EXIT_OK
from nsb_transport.runner import RunDirError, prepare_run_dir
from nsb_transport.scenario import load_scenario

STOP_TIMEOUT_S = 20.0  # SIGINT -> exit of a node, before SIGTERM and SIGKILL
# The recorder is on no critical path (its subscriptions keep QOS_DEPTH messages): on a small
# machine it should take the cores only when the simulator and the adaptation nodes wait.
RECORDER_NICE = 10
BENCH_LOCKSTEP_S = 10.0  # default simulated stretch of a lockstep benchmark run [s]
BENCH_REALTIME_S = 5.0  # simulated (= wall) time of the real-time benchmark run [s]
DISCOVERY_RANGES = ("LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``nsb-transport launch``."""
    parser.add_argument("scenario", type=Path, help="scenario file (YAML)")
    parser.add_argument(
        "--out",
        type=Path,
        help="run directory (default bags/<scenario>-graph-<date>, as the embedded runner's)",
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID of the graph (0..232)")
    parser.add_argument("--discovery-range", choices=DISCOVERY_RANGES, default="LOCALHOST")
    parser.add_argument(
        "--compose-adaptation", action="store_true", help="all adaptation nodes in one process"
    )
    parser.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    parser.add_argument("--no-record", action="store_true", help="no recorder node (no bag, no figures)")
    parser.add_argument(
        "--separate-recorder",
        action="store_true",
        help="the recorder in its own process (default: in the simulator's, which costs less CPU)",
    )
    parser.add_argument("--no-plot", action="store_true", help="skip the figures")
    parser.add_argument("--log-dir", type=Path, help="node logs (default RUN_DIR/logs)")
    parser.add_argument(
        "--benchmark",
        action="store_true",
        help="benchmark instead of one run: the lockstep real-time factor over --duration "
        f"(default {BENCH_LOCKSTEP_S:g} s), then the real-time mode's state->servo latency over "
        f"{BENCH_REALTIME_S:g} s, each with separate and with composed adaptation nodes "
        "(recorded, no figures)",
    )
    parser.add_argument(
        "--recorder-nice",
        type=int,
        default=RECORDER_NICE,
        help=f"niceness of a separate recorder (default {RECORDER_NICE}: it buffers and catches up, "
        "the lockstep chain simulator -> adaptation -> simulator gets the cores first)",
    )


@dataclass
class Graph:
    """The processes of one launched graph and where their output goes."""

    processes: dict[str, subprocess.Popen] = field(default_factory=dict)
    logs: dict[str, Path] = field(default_factory=dict)

    def start(self, name: str, argv: list[str], env: dict[str, str], log_dir: Path, nice: int = 0) -> None:
        """Start ``argv`` as node ``name`` with stdout and stderr in ``log_dir/<name>.log``, at
        scheduling niceness ``nice`` (added to this process's)."""
        log = log_dir / f"{name.strip('/').replace('/', '_')}.log"
        self.logs[name] = log
        with open(log, "w") as stream:
            self.processes[name] = subprocess.Popen(
                argv,
                env=env,
                stdout=stream,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=(lambda: os.nice(nice)) if nice else None,
            )

    def stop(self, names: list[str] | None = None, timeout_s: float = STOP_TIMEOUT_S) -> dict[str, int]:
        """SIGINT to ``names`` (default all), then SIGTERM and SIGKILL to those still running
        after ``timeout_s`` [s]; returns their exit codes."""
        names = list(self.processes) if names is None else names
        for name in names:
            if self.processes[name].poll() is None:
                self.processes[name].send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout_s
        for sig in (signal.SIGTERM, signal.SIGKILL):
            for name in names:
                process = self.processes[name]
                try:
                    process.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    process.send_signal(sig)
            deadline = time.monotonic() + 5.0
        return {name: self.processes[name].wait() for name in names}


def node_command(module: str, ros_args: list[str], extra: list[str] | None = None) -> list[str]:
    """The command line of a node module of this project in this interpreter."""
    code = f"import sys; from {module} import main; sys.exit(main())"
    return [sys.executable, "-c", code, *(extra or []), "--ros-args", *ros_args]


def _params(**values: object) -> list[str]:
    out = []
    for key, value in values.items():
        if isinstance(value, bool):
            value = "true" if value else "false"
        elif isinstance(value, (list, tuple)):
            value = "[" + ",".join(f"'{v}'" for v in value) + "]"
        out += ["-p", f"{key}:={value}"]
    return out


def graph_environment(domain_id: int | None, discovery_range: str = "LOCALHOST") -> dict[str, str]:
    """The environment of the graph's processes."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range
    if domain_id is not None:
        if not 0 <= domain_id <= 232:
            raise ValueError(f"--domain-id must be in 0..232, got {domain_id}")
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def start_graph(
    scenario_path: Path,
    run_dir: Path,
    *,
    mode: str = "lockstep",
    domain_id: int | None = None,
    discovery_range: str = "LOCALHOST",
    compose_adaptation: bool = False,
    duration_s: float | None = None,
    record: bool = True,
    log_dir: Path | None = None,
    sim_params: dict | None = None,
    recorder_nice: int = RECORDER_NICE,
    separate_recorder: bool = False,
) -> Graph:
    """Start every process of the graph for ``scenario_path``; the simulator writes
    ``run_dir/summary.json`` when it ends. The recorder (``record``) runs in the simulator's
    process unless ``separate_recorder``."""
    scenario = load_scenario(scenario_path)
    n = len(scenario.vehicle_pos_enu)
    env = graph_environment(domain_id, discovery_range)
    log_dir = log_dir or run_dir / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    common = {"scenario": str(Path(scenario_path).resolve()), "mode": mode}
    graph = Graph()
    waited = ["/controller"] + [f"/uav{i}/adaptation" for i in range(1, n + 1)]
    if record:
        waited.append("/recorder")
    if record and separate_recorder:
        graph.start(
            "/recorder",
            node_command(
                "nsb_ros.recorder", _params(bag_dir=run_dir / "bag", n_vehicles=n, use_sim_time=True)
            ),
            env,
            log_dir,
            nice=recorder_nice,
        )
    graph.start(
        "/controller", node_command("controller_node.controller_node", _params(**common)), env, log_dir
    )
    if compose_adaptation:
        vehicles = ",".join(str(i) for i in range(1, n + 1))
        graph.start(
            "/adaptation",
            node_command("adaptation_node.adaptation_node", _params(**common), ["--compose", vehicles]),
            env,
            log_dir,
        )
    else:
        for i in range(1, n + 1):
            graph.start(
                f"/uav{i}/adaptation",
                node_command("adaptation_node.adaptation_node", [*_params(**common), "-r", f"__ns:=/uav{i}"]),
                env,
                log_dir,
            )
    sim = {
        **common,
        "run_dir": str(run_dir),
        "wait_for_nodes": waited,
        "duration_s": float(duration_s or 0.0),
    }
    if record and not separate_recorder:
        sim["record_bag_dir"] = str(run_dir / "bag")
    sim |= sim_params or {}
    graph.start("/sim", node_command("sim_node.sim_node", _params(**sim)), env, log_dir)
    return graph


def supervise(graph: Graph, drain_s: float = 1.0) -> int:
    """Wait for the simulator to end the run (Ctrl-C stops it first); a recorder that dies stops
    the run (the bag would be lost). Other nodes that die are the simulator's business (lockstep
    timeout, real-time fallback). Leaves ``drain_s`` [s] for the recorder to take the last
    messages; returns the simulator's exit status."""
    try:
        while (status := graph.processes["/sim"].poll()) is None:
            recorder = graph.processes.get("/recorder")
            if recorder is not None and recorder.poll() is not None:
                print("nsb-transport launch: the recorder exited early; stopping", file=sys.stderr)
                graph.stop(["/sim"])
                return 1
            time.sleep(0.1)
    except KeyboardInterrupt:
        graph.stop(["/sim"])
        return EXIT_INTERRUPTED
    time.sleep(drain_s)
    return status


def finish_run(run_dir: Path, record: bool, plot: bool) -> dict:
    """Merge the recorder's counts into summary.json and draw the figures; the summary."""
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    counts_file = run_dir / "bag_counts.json"
    if record and counts_file.exists():
        counts = json.loads(counts_file.read_text())
        summary["message_counts"] = counts.get("counts", {})
    if summary:
        summary_path.write_text(json.dumps(summary, indent=2))
    if plot and record and summary and (run_dir / "bag").exists():
        from nsb_transport.analysis.figures import plot_run

        summary["figures"] = [str(p) for p in plot_run(run_dir)]
    return summary


def run(args: argparse.Namespace) -> int:
    """``nsb-transport launch``: exit 0 done, 1 the run stopped early or a node failed, 2 bad
    input, 3 the simulation diverged, 130 interrupted."""
    from datetime import datetime

    try:
        scenario = load_scenario(args.scenario)
    except (OSError, ValueError) as exc:
        print(f"nsb-transport launch: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.benchmark:
        return benchmark(args)
    run_dir = args.out or Path("bags") / f"{scenario.name}-graph-{datetime.now():%Y%m%d-%H%M%S}"
    try:
        prepare_run_dir(run_dir, args.overwrite)
    except RunDirError as exc:
        print(f"nsb-transport launch: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    Path(run_dir, "scenario.yaml").write_text(Path(args.scenario).read_text())
    record = not args.no_record
    try:
        graph = start_graph(
            args.scenario,
            run_dir,
            mode=args.mode,
            domain_id=args.domain_id,
            discovery_range=args.discovery_range,
            compose_adaptation=args.compose_adaptation,
            duration_s=args.duration,
            record=record,
            log_dir=args.log_dir,
            recorder_nice=args.recorder_nice,
            separate_recorder=args.separate_recorder,
        )
    except ValueError as exc:
        print(f"nsb-transport launch: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(
        f"nsb-transport launch: {len(graph.processes)} processes, logs in {graph.logs['/sim'].parent}",
        file=sys.stderr,
    )
    status = supervise(graph)
    codes = graph.stop()
    summary = finish_run(run_dir, record, not args.no_plot)
    print(json.dumps({"run_dir": str(run_dir), "exit_codes": codes, **summary.get("graph", {})}, indent=2))
    known = (EXIT_OK, EXIT_CHECKS_FAILED, EXIT_BAD_INPUT, EXIT_DIVERGED, EXIT_INTERRUPTED)
    return status if status in known else 1


def benchmark(args: argparse.Namespace) -> int:
    """``nsb-transport launch SCENARIO --benchmark``: one recorded graph run per configuration
    (lockstep and real time, each with separate and with composed adaptation nodes), each in a
    temporary run directory (or under ``--out``); prints one JSON line per run and returns 0
    when every run completed."""
    import tempfile

    runs = [
        ("lockstep", False, args.duration or BENCH_LOCKSTEP_S),
        ("lockstep", True, args.duration or BENCH_LOCKSTEP_S),
        ("realtime", False, BENCH_REALTIME_S),
        ("realtime", True, BENCH_REALTIME_S),
    ]
    failed = 0
    with tempfile.TemporaryDirectory(prefix="nsb-bench-") as tmp:
        base = args.out or Path(tmp)
        for k, (mode, composed, duration_s) in enumerate(runs):
            run_dir = base / f"bench-{k}-{mode}{'-composed' if composed else ''}"
            if run_dir.exists():
                shutil.rmtree(run_dir)
            run_dir.mkdir(parents=True)
            graph = start_graph(
                args.scenario,
                run_dir,
                mode=mode,
                domain_id=args.domain_id,
                discovery_range=args.discovery_range,
                compose_adaptation=composed,
                duration_s=duration_s,
                recorder_nice=args.recorder_nice,
                separate_recorder=args.separate_recorder,
            )
            status = supervise(graph)
            graph.stop()
            summary = finish_run(run_dir, record=True, plot=False)
            g = summary.get("graph", {})
            line = {
                "mode": mode,
                "adaptation": "composed" if composed else "separate",
                "sim_s": summary.get("sim_time_s"),
                "real_time_factor": g.get("real_time_factor"),
                "sim_ms_per_period": g.get("sim_ms_per_period"),
            }
            if mode == "realtime":
                line |= {
                    key: g.get(key)
                    for key in ("state_to_servo_latency_ms", "missed_deadlines", "periods", "sim_overruns")
                }
                line["fallback_events"] = len(g.get("fallback_events", []))
            print(json.dumps(line), flush=True)
            failed += status != 0
            if status == EXIT_INTERRUPTED:
                return EXIT_INTERRUPTED
    return 1 if failed else 0
