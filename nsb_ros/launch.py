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

The launcher owns its graph. The nodes run in one process group of their own (so a terminal's
Ctrl-C reaches the launcher alone, which stops the simulator first: its summary says
``complete: false``); SIGINT, SIGTERM and SIGHUP to the launcher stop every node (SIGINT, then
SIGTERM and SIGKILL to the group after ``STOP_TIMEOUT_S``), a second one kills the group at once;
the nodes end with the launcher also when it is killed with -9 (``node_main.watch_launcher``).
A node that dies of a signal is reported on the console with its name, and the Fast DDS
shared-memory files it owned are removed. Exit status as ``nsb-transport run``'s: 0 complete and
every applicable check passed, 1 a check failed or a node failed, 2 bad input (a busy
``--domain-id`` included), 3 diverged, 130 interrupted.

DDS isolation (``nsb_ros.isolation``): a ROS domain id of its own (``--domain-id``, refused if
another launch or any other RTPS program uses it; default the first free one), held for the
graph's lifetime; DDS on loopback only (a Fast DDS profile ``RUN_DIR/fastdds_loopback.xml``:
UDPv4 on 127.0.0.1 and shared memory) unless ``--network`` (Fast DDS's defaults, every
interface; ``--discovery-range``, default SUBNET there). This module imports no ROS: the nodes
run in their own processes.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from nsb_ros import isolation
from nsb_ros.graph_table import RECORDER_NICE, NodeSpec, graph_nodes
from nsb_ros.node_main import LAUNCHER_PID_ENV
from nsb_ros.realtime import EVENT_LOG_PREFIX, event_line
from nsb_ros.run_id import EXIT_FOREIGN_RUN, foreign_run_line, new_run_id
from nsb_transport.commands import (
    EXIT_BAD_INPUT,
    EXIT_CHECKS_FAILED,
    EXIT_DIVERGED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    add_live_arguments,
)
from nsb_transport.faults import fault_message, is_fault, reserve_disk
from nsb_transport.live import LIVE_HOST
from nsb_transport.runner import RunDirError, RunFaultError, close_stopped_bag, prepare_run_dir, write_summary
from nsb_transport.scenario import load_scenario

HELP = "run a scenario as a ROS 2 node graph and record it"  # in `nsb-transport --help`
STOP_TIMEOUT_S = 20.0  # SIGINT -> exit of a node, before SIGTERM and SIGKILL
KILL_TIMEOUT_S = 5.0  # SIGTERM -> exit, before SIGKILL
FOREIGN_GRACE_S = 10.0  # a node stopped on another run's traffic -> the simulator's own end [s]
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
PROFILE_NAME = "fastdds_loopback.xml"
PROCESSES_NAME = "processes.json"  # RUN_DIR/logs/: name -> pid of every node
POLL_S = 0.1  # the launcher's look at its nodes [s]
SHM_WATCH_POLLS = 10  # polls between two notes of the nodes' shared-memory files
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
    parser.add_argument(
        "--domain-id",
        type=int,
        help="ROS_DOMAIN_ID of the graph (0..232; refused if in use; default: the first free one of 1..101)",
    )
    parser.add_argument(
        "--network",
        action="store_true",
        help="DDS on every interface (Fast DDS defaults); default: loopback and shared memory only",
    )
    parser.add_argument(
        "--discovery-range",
        choices=DISCOVERY_RANGES,
        help="ROS_AUTOMATIC_DISCOVERY_RANGE with --network (default SUBNET)",
    )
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
    add_live_arguments(parser)


@dataclass
class Graph:
    """The processes of one launched graph, in one process group, and where their output goes;
    ``domain`` is the domain lock they share (None: a graph on an unlocked domain), ``run_id``
    the run's id (``nsb_ros.run_id``)."""

    domain: isolation.DomainLock | None = None
    run_id: str = ""
    processes: dict[str, subprocess.Popen] = field(default_factory=dict)
    logs: dict[str, Path] = field(default_factory=dict)
    pgid: int = 0
    shm: dict[str, set[str]] = field(default_factory=dict)  # name -> Fast DDS segments it owns
    signalled: set[str] = field(default_factory=set)  # nodes this launcher stopped or killed
    reported: set[str] = field(default_factory=set)
    foreign: tuple[str, str, str] | None = None  # (line, run id, topic) of a node another run stopped
    _events_read: int = 0  # bytes of the simulator's log looked at for fallback events

    def print_events(self) -> None:
        """Print the fallback events the simulator logged since the last call."""
        log = self.logs.get("/sim")
        if log is None or not log.exists():
            return
        with open(log, "rb") as stream:
            stream.seek(self._events_read)
            data = stream.read()
        whole = data[: data.rfind(b"\n") + 1]  # a line being written waits for the next call
        self._events_read += len(whole)
        for line in whole.decode(errors="replace").splitlines():
            if line.startswith(EVENT_LOG_PREFIX):
                event = json.loads(line[len(EVENT_LOG_PREFIX) :])
                print(f"nsb-transport launch: fallback: {event_line(event)}", file=sys.stderr)

    def start(self, name: str, argv: list[str], env: dict[str, str], log_dir: Path, nice: int = 0) -> None:
        """Start ``argv`` as node ``name`` with stdout and stderr in ``log_dir/<name>.log``, at
        scheduling niceness ``nice`` (added to this process's), in the graph's process group."""
        log = log_dir / f"{name.strip('/').replace('/', '_')}.log"
        self.logs[name] = log

        def child() -> None:
            # A shell starts background jobs with SIGINT ignored, which exec keeps: the node
            # would never see the launcher's SIGINT.
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            if nice:
                os.nice(nice)

        with open(log, "w") as stream:
            process = subprocess.Popen(
                argv,
                env={**env, LAUNCHER_PID_ENV: str(os.getpid())},
                stdout=stream,
                stderr=subprocess.STDOUT,
                process_group=self.pgid,
                preexec_fn=child,
                pass_fds=() if self.domain is None else (self.domain.fd,),
            )
        self.processes[name] = process
        self.pgid = self.pgid or process.pid
        (log_dir / PROCESSES_NAME).write_text(
            json.dumps({n: p.pid for n, p in self.processes.items()}, indent=2)
        )

    def _signal_group(self, sig: int) -> None:
        # Only while a member is unreaped: until then its pgid cannot be reused.
        self.signalled.update(self.processes)
        if any(p.returncode is None for p in self.processes.values()):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.pgid, sig)

    def kill(self) -> None:
        """SIGKILL to every process of the graph, now."""
        self._signal_group(signal.SIGKILL)

    def stop(self, names: list[str] | None = None, timeout_s: float = STOP_TIMEOUT_S) -> dict[str, int]:
        """SIGINT to ``names`` (default all), then SIGTERM and SIGKILL to those still running
        after ``timeout_s`` [s] (to the whole group when stopping all); returns their exit
        codes, after reporting any that died of a signal."""
        everything = names is None
        names = list(self.processes) if everything else names
        self.signalled.update(names)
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
                    if everything:
                        self._signal_group(sig)
                    else:
                        process.send_signal(sig)
            deadline = time.monotonic() + KILL_TIMEOUT_S
        codes = {name: self.processes[name].wait() for name in names}
        self.check_nodes()
        if everything and self.domain is not None:
            self.domain.release()  # the nodes' copies of the lock are gone with them
        return codes

    def close(self) -> None:
        """Kill whatever of the graph still runs and release the domain: nothing outlives this."""
        self.kill()
        for process in self.processes.values():
            process.wait()
        self.check_nodes()
        if self.domain is not None:
            self.domain.release()

    def watch_shm(self) -> None:
        """Note the Fast DDS segments each running node owns (to clean them if it is killed)."""
        for name, process in self.processes.items():
            if process.poll() is None:
                self.shm.setdefault(name, set()).update(isolation.shm_locks_of(process.pid))

    def check_foreign(self) -> tuple[str, str, str] | None:
        """(line, foreign run id, topic) of the first node that stopped on another run's traffic
        (exit status ``EXIT_FOREIGN_RUN``, its line from its log), kept in ``foreign``."""
        if self.foreign is None:
            for name, process in self.processes.items():
                if process.poll() == EXIT_FOREIGN_RUN and self.logs[name].exists():
                    self.foreign = foreign_run_line(self.logs[name].read_text(errors="replace"))
                    if self.foreign is not None:
                        break
        return self.foreign

    def check_nodes(self) -> list[str]:
        """Remove the shared-memory files of each node that died of a signal since the last call
        and report those this launcher did not signal (name, pid, signal, log); returns the
        names reported."""
        dead = []
        for name, process in self.processes.items():
            code = process.poll()
            if code is None or code >= 0 or name in self.reported:
                continue
            self.reported.add(name)
            removed = isolation.remove_dead_segments(self.shm.get(name, set()))
            if name in self.signalled:
                continue
            dead.append(name)
            print(
                f"nsb-transport launch: node {name} (pid {process.pid}) was killed by "
                f"{signal.Signals(-code).name}; log {self.logs[name]}"
                + (
                    f"; removed its {len(removed)} Fast DDS files from {isolation.SHM_DIR}" if removed else ""
                ),
                file=sys.stderr,
            )
        return dead


def node_command(module: str, ros_args: list[str], extra: list[str] | None = None) -> list[str]:
    """The command line of a node module of this project in this interpreter."""
    code = f"import sys; from {module} import main; sys.exit(main())"
    return [sys.executable, "-c", code, *(extra or []), "--ros-args", *ros_args]


def _yaml_string(text: str) -> str:
    """``text`` as a single-quoted YAML scalar: ROS reads `-p key:=value` as YAML, so an unquoted
    run id of decimal digits only ("26670651", 2 % of them) arrived as an integer and every node
    failed to declare its string parameter."""
    return "'" + text.replace("'", "''") + "'"


def _params(**values: object) -> list[str]:
    out = []
    for key, value in values.items():
        if isinstance(value, bool):
            value = "true" if value else "false"
        elif isinstance(value, (list, tuple)):
            value = "[" + ",".join(_yaml_string(str(v)) for v in value) + "]"
        elif isinstance(value, str):
            value = _yaml_string(value)
        out += ["-p", f"{key}:={value}"]
    return out


def graph_environment(
    domain_id: int | None, profile: Path | None = None, discovery_range: str | None = None
) -> dict[str, str]:
    """The environment of the graph's processes: ``domain_id`` (None: this process's), the
    loopback ``profile`` (None: Fast DDS's defaults, every interface, in ``discovery_range``,
    default SUBNET)."""
    env = dict(os.environ)
    for name in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        env.pop(name, None)
    if profile is None:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery_range or "SUBNET"
    else:
        # rmw's LOCALHOST range would add sockets on every interface (nsb_ros.isolation).
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def start_graph(
    scenario_path: Path,
    run_dir: Path,
    *,
    mode: str = "lockstep",
    domain_id: int | None = None,
    domain: isolation.DomainLock | None = None,
    network: bool = False,
    discovery_range: str | None = None,
    compose_adaptation: bool = False,
    duration_s: float | None = None,
    record: bool = True,
    log_dir: Path | None = None,
    sim_params: dict | None = None,
    recorder_nice: int = RECORDER_NICE,
    separate_recorder: bool = False,
    live_port: int = 0,
    run_id: str | None = None,
) -> Graph:
    """Start every process of the graph for ``scenario_path`` on ROS domain ``domain_id``
    (None: a free one; DomainBusyError if it is in use) or on the acquired ``domain`` (released
    by ``Graph.close``, also if this fails), on loopback unless ``network``; the
    simulator writes ``run_dir/summary.json`` when it ends. The recorder (``record``) runs in the
    simulator's process unless ``separate_recorder``; ``live_port`` > 0: it serves the live view
    there (``nsb_ros.graph_table``). ``run_id``: the run's id, in every node's name and message
    (None or empty: a new one, ``run_id.new_run_id``)."""
    graph = Graph(domain=domain or isolation.acquire_domain(domain_id), run_id=run_id or new_run_id())
    try:
        n = len(load_scenario(scenario_path).vehicle_pos_enu)
        log_dir = log_dir or run_dir / "logs"
        log_dir.mkdir(parents=True, exist_ok=True)
        domain_id = graph.domain.domain_id
        profile = None if network else isolation.write_loopback_profile(run_dir / PROFILE_NAME, domain_id)
        env = graph_environment(domain_id, profile, discovery_range)
        nodes = graph_nodes(
            scenario_path, run_dir, n, mode=mode, compose_adaptation=compose_adaptation,
            duration_s=duration_s, record=record, separate_recorder=separate_recorder,
            recorder_nice=recorder_nice, live_port=live_port,
            sim_params=sim_params, run_id=graph.run_id,
        )  # fmt: skip
        for name, argv, nice in process_commands(nodes):
            graph.start(name, argv, env, log_dir, nice=nice)
    except BaseException:
        graph.close()
        raise
    return graph


def process_commands(nodes: list[NodeSpec]) -> list[tuple[str, list[str], int]]:
    """(name, command line in this interpreter, niceness) of each row of the graph table."""
    commands = []
    for spec in nodes:
        ros_args = _params(**spec.parameters)
        if spec.namespace:
            ros_args += ["-r", f"__ns:={spec.namespace}"]
        commands.append((spec.name, node_command(spec.module, ros_args, list(spec.arguments)), spec.nice))
    return commands


def supervise(graph: Graph, drain_s: float = 1.0) -> int:
    """Wait for the simulator to end the run (Ctrl-C stops it first); a recorder that dies stops
    the run (the bag would be lost), and so does a node that another run's traffic stopped
    (``Graph.check_foreign``: status 1; the simulator gets ``FOREIGN_GRACE_S`` to end by
    itself). Other nodes that die are the simulator's business (lockstep timeout, real-time
    fallback); one killed by a signal is reported at once. Leaves ``drain_s`` [s] for the
    recorder to take the last messages; returns the simulator's exit status."""
    try:
        polls = 0
        while (status := graph.processes["/sim"].poll()) is None:
            if polls % SHM_WATCH_POLLS == 0:
                graph.watch_shm()
            polls += 1
            graph.check_nodes()
            graph.print_events()
            recorder = graph.processes.get("/recorder")
            if recorder is not None and recorder.poll() is not None:
                print("nsb-transport launch: the recorder exited early; stopping", file=sys.stderr)
                graph.stop(["/sim"])
                return 1
            if graph.check_foreign() is not None:
                # The simulator sees the other run too, most often at once: a stop signal would
                # land while it closes its bag (aborted then).
                with contextlib.suppress(subprocess.TimeoutExpired):
                    graph.processes["/sim"].wait(timeout=FOREIGN_GRACE_S)
                graph.stop(["/sim"])
                return EXIT_CHECKS_FAILED
            time.sleep(POLL_S)
    except KeyboardInterrupt:
        graph.stop(["/sim"])
        return EXIT_INTERRUPTED
    graph.check_nodes()
    graph.print_events()
    time.sleep(drain_s)
    return status


def exit_status(sim_status: int, summary: dict) -> int:
    """``nsb-transport run``'s exit status for a graph run whose simulator exited with
    ``sim_status`` and wrote ``summary``."""
    from nsb_transport.analysis.metrics import failed_checks

    if sim_status == EXIT_OK:
        return EXIT_CHECKS_FAILED if "checks" not in summary or failed_checks(summary) else EXIT_OK
    if sim_status in (EXIT_DIVERGED, EXIT_INTERRUPTED):
        return sim_status
    return EXIT_CHECKS_FAILED  # a node failed: lockstep timeout, recorder lost, killed


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP while in use: the first raises KeyboardInterrupt (the orderly
    stop, simulator first), any later one kills ``graph`` at once."""

    def __init__(self) -> None:
        self.graph: Graph | None = None
        self.received: list[int] = []

    def __enter__(self) -> StopSignals:
        self._saved = {sig: signal.signal(sig, self._handle) for sig in STOP_SIGNALS}
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, frame: object) -> None:
        self.received.append(signum)
        if len(self.received) == 1:
            raise KeyboardInterrupt
        if self.graph is not None:
            self.graph.kill()


def finish_run(run_dir: Path, record: bool, plot: bool) -> dict:
    """Merge the recorder's counts (and a write fault that stopped it) into summary.json and
    draw the figures; the summary. RunFaultError if summary.json or a figure cannot be written."""
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    counts_file = run_dir / "bag_counts.json"
    if record and counts_file.exists():
        counts = json.loads(counts_file.read_text())
        summary["message_counts"] = counts.get("counts", {})
        if counts.get("fault") and summary:
            summary |= {"complete": False, "error": counts["fault"]}
    if summary:
        write_summary(run_dir, summary)
    if plot and record and summary and not summary.get("error") and (run_dir / "bag").exists():
        from nsb_transport.figures import FIG5_FILENAME, FIG6_FILENAME, plot_run

        try:
            summary["figures"] = [str(p) for p in plot_run(run_dir)]
        except OSError as exc:
            raise RunFaultError(fault_message(exc, f"the figures in {run_dir}")) from None
        except KeyboardInterrupt:  # the run is whole; a figure may be half drawn: none is left
            for name in (FIG5_FILENAME, FIG6_FILENAME):
                Path(run_dir, name).unlink(missing_ok=True)
            raise
    return summary


def note_foreign_run(run_dir: Path, summary: dict, graph: Graph) -> dict:
    """summary.json of a run that another run's traffic stopped through one of its nodes
    (``Graph.foreign``): not complete, ``error`` that node's line, ``foreign_run`` the run and
    topic; written and returned."""
    line, run, topic = graph.foreign
    summary = summary | {
        "run_id": summary.get("run_id", graph.run_id),
        "complete": False,
        "error": line.strip(),
        "foreign_run": {"run_id": run, "topic": topic},
    }
    write_summary(run_dir, summary)
    return summary


def ran(run_dir: Path) -> bool:
    """Whether the graph in ``run_dir`` left anything of a run: a summary, or a bag with a whole
    chunk (a recorder that started but got nothing leaves a bag with no chunk)."""
    from nsb_transport.bag.check import check_bag
    from nsb_transport.bag.types import BagError

    if (run_dir / "summary.json").exists():
        return True
    try:
        return check_bag(run_dir / "bag").chunks > 0
    except (BagError, OSError):
        return False


def run(args: argparse.Namespace) -> int:
    """``nsb-transport launch``: exit status as ``nsb-transport run``'s (``exit_status``)."""
    from datetime import datetime

    if args.discovery_range and not args.network:
        print("nsb-transport launch: --discovery-range needs --network", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        scenario = load_scenario(args.scenario)
    except (OSError, ValueError) as exc:
        print(f"nsb-transport launch: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.benchmark:
        return benchmark(args)
    run_dir = args.out or Path("bags") / f"{scenario.name}-graph-{datetime.now():%Y%m%d-%H%M%S}"
    try:  # before the run directory: a refused launch leaves nothing behind
        domain = isolation.acquire_domain(args.domain_id)
    except ValueError as exc:
        print(f"nsb-transport launch: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        prepare_run_dir(run_dir, args.overwrite)
    except RunDirError as exc:
        domain.release()
        print(f"nsb-transport launch: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        Path(run_dir, "scenario.yaml").write_text(Path(args.scenario).read_text())
    except OSError as exc:  # before the run: leave nothing behind
        domain.release()
        shutil.rmtree(run_dir, ignore_errors=True)
        print(f"nsb-transport launch: {fault_message(exc, str(run_dir / 'scenario.yaml'))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    reserve_disk(run_dir)
    record = not args.no_record
    graph = summary = None
    status = EXIT_OK
    with StopSignals() as stop:
        try:
            graph = start_graph(
                args.scenario,
                run_dir,
                mode=args.mode,
                domain=domain,
                network=args.network,
                discovery_range=args.discovery_range,
                compose_adaptation=args.compose_adaptation,
                duration_s=args.duration,
                record=record,
                log_dir=args.log_dir,
                recorder_nice=args.recorder_nice,
                separate_recorder=args.separate_recorder,
                live_port=args.live_port if args.live else 0,
            )
            stop.graph = graph
            print(
                f"nsb-transport launch: run {graph.run_id}, {len(graph.processes)} processes on ROS domain "
                f"{graph.domain.domain_id} ({'every interface' if args.network else 'loopback only'}), "
                f"logs in {graph.logs['/sim'].parent}"
                + (f"; live view ws://{LIVE_HOST}:{args.live_port} (the recorder's)" if args.live else ""),
                file=sys.stderr,
            )
            status = supervise(graph)
            codes = graph.stop()
            summary = finish_run(run_dir, record, not args.no_plot and status != EXIT_INTERRUPTED)
            if graph.check_foreign() is not None and "foreign_run" not in summary:
                summary = note_foreign_run(run_dir, summary, graph)
        except ValueError as exc:  # bad parameters
            print(f"nsb-transport launch: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except OSError as exc:  # the launcher's own files: logs, profile, processes.json
            if graph is not None:
                graph.stop()
            print(
                f"nsb-transport launch: {fault_message(exc, f'the run directory {run_dir}')}", file=sys.stderr
            )
            return EXIT_CHECKS_FAILED
        except RunFaultError as exc:  # summary.json or a figure
            print(f"nsb-transport launch: {exc}", file=sys.stderr)
            return EXIT_CHECKS_FAILED
        except KeyboardInterrupt:  # while starting, draining or drawing the figures
            if graph is not None:
                graph.stop()
            status = EXIT_INTERRUPTED
        finally:
            if graph is not None:
                graph.close()
    if status == EXIT_INTERRUPTED and not ran(run_dir):
        shutil.rmtree(run_dir, ignore_errors=True)
        print("nsb-transport launch: interrupted during set-up; no run directory left", file=sys.stderr)
        return EXIT_INTERRUPTED
    if summary is None:  # interrupted after the simulator's summary: the run directory is whole
        print(f"nsb-transport launch: interrupted; {run_dir} holds the run", file=sys.stderr)
        return EXIT_INTERRUPTED
    error = summary.get("error")
    if record and is_fault(error):  # the bag's writer was stopped: close it if there is room now
        print(f"nsb-transport launch: {error}; {close_stopped_bag(run_dir / 'bag')}", file=sys.stderr)
        return EXIT_CHECKS_FAILED
    if error and error != "interrupted":
        print(f"nsb-transport launch: {error}", file=sys.stderr)
    if codes["/sim"] < 0 and record and not args.separate_recorder:
        print(
            f"nsb-transport launch: the bag in {run_dir / 'bag'} was not closed; "
            f"`nsb-transport recover {run_dir}` rebuilds its index and metadata",
            file=sys.stderr,
        )
    print(json.dumps({"run_dir": str(run_dir), "exit_codes": codes, **summary.get("graph", {})}, indent=2))
    return exit_status(status, summary)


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
                network=args.network,
                discovery_range=args.discovery_range,
                compose_adaptation=composed,
                duration_s=duration_s,
                recorder_nice=args.recorder_nice,
                separate_recorder=args.separate_recorder,
            )
            try:
                status = supervise(graph)
                graph.stop()
            finally:
                graph.close()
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
