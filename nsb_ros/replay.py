"""``nsb-transport replay RUN_DIR``: publish a recorded run's topics with /clock, or check a
controller against it.

    nsb-transport replay RUN_DIR [--rate R] [--topics T ...] [--loop] [--domain-id N]
                                 [--clock | --no-clock] [--wait-subscribers S]
    nsb-transport replay RUN_DIR --check-controller [--tolerance TOL] [--scenario FILE]

RUN_DIR is a run directory (with ``bag/``) or a bag directory itself. Messages go out as their
recorded CDR bytes (``Publisher.publish(bytes)``: no (de)serialisation, any message type) in
log-time order, message k at ``start + (log_time_k - log_time_0) / rate`` on the monotonic
clock, so lateness never accumulates. With ``--clock`` (default) /clock is published: the
recorded /clock messages if the bag has them (whatever ``--topics`` says), else one Clock of
the log time before every message that advances it. Publishers are reliable, keep-last 1000;
a topic that the bag says was offered transient local only (/tf_static, /scene) is published
so again, keep-last 1, as tf2 latches /tf_static: a viewer that starts later still gets it.

``--check-controller`` runs a fresh NsbController of the run's scenario.yaml (or ``--scenario``)
in-process on the recorded sim topics and compares its v_c with the recorded /uav{i}/cmd_vel
(see ``nsb_ros.replay_check``); exit 0 when the largest difference is within ``--tolerance``,
1 otherwise.

Exit status: 0 done, 1 controller check failed, 2 bad input (missing or corrupt run directory,
unknown topic, bad option), 130 interrupted. Importing this module does not import rclpy.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nsb_transport.commands import (
    EXIT_BAD_INPUT,
    EXIT_CHECKS_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    add_live_arguments,
)

HELP = "publish a recorded run's topics with /clock"  # in `nsb-transport --help`
CLOCK_TOPIC = "/clock"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
PUBLISHER_DEPTH = 1000
ACK_TIMEOUT_S = 5.0  # wait this long at the end of a pass for reliable readers to acknowledge [s]
DEFAULT_TOLERANCE = 1e-6  # m/s (rad/s for the yaw rate): float32 scans and t = 0 give ~1e-7
_NS_PER_S = 1_000_000_000
_COMPONENTS = ("vx", "vy", "vz", "yaw rate")


def _positive(text: str) -> float:
    value = float(text)
    if not (value > 0.0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _domain(text: str) -> int:
    value = int(text)
    if not 0 <= value <= 232:
        raise argparse.ArgumentTypeError(f"must be a ROS domain id in 0..232, got {text}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``nsb-transport replay``."""
    parser.add_argument("run_dir", help="run directory (holding bag/) or a rosbag2 bag directory")
    parser.add_argument("--rate", type=_positive, default=1.0, help="playback speed factor (default 1)")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="publish only these topics")
    parser.add_argument("--loop", action="store_true", help="start over at the end, until Ctrl-C")
    parser.add_argument(
        "--domain-id", type=_domain, help="ROS_DOMAIN_ID to publish on (default: environment)"
    )
    parser.add_argument(
        "--clock",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="publish /clock (default: yes)",
    )
    parser.add_argument(
        "--wait-subscribers",
        type=float,
        metavar="S",
        help="wait up to S seconds for every topic to have a subscriber before starting (default 2;"
        " with --live: for a client to subscribe, default until one does)",
    )
    add_live_arguments(parser)
    parser.add_argument(
        "--check-controller",
        action="store_true",
        help="instead of publishing: compare a fresh controller's v_c with the recorded one",
    )
    parser.add_argument(
        "--tolerance",
        type=_positive,
        default=DEFAULT_TOLERANCE,
        help=f"largest |v_c difference| accepted by --check-controller (default {DEFAULT_TOLERANCE:g})",
    )
    parser.add_argument(
        "--scenario", help="scenario YAML for --check-controller (default RUN_DIR/scenario.yaml)"
    )


def find_bag(run_dir: Path | str) -> Path:
    """The bag directory of a run directory (``RUN_DIR/bag``) or ``run_dir`` itself if it is a
    bag. FileNotFoundError naming what is missing."""
    path = Path(run_dir)
    if not path.is_dir():
        raise FileNotFoundError(f"run directory {path} does not exist")
    for candidate in (path / "bag", path):
        if (candidate / "metadata.yaml").is_file():
            return candidate
    raise FileNotFoundError(
        f"{path} holds no bag (neither {path / 'bag'}/metadata.yaml nor {path}/metadata.yaml)"
    )


@dataclass(frozen=True)
class Playback:
    """What a replay did: messages published per topic, the schedule lateness of the messages
    (wall time of publishing minus due time, (k,) [s]) and the wall duration of the last pass [s]."""

    counts: dict[str, int]
    lateness_s: np.ndarray
    duration_s: float


def _messages(bag_dir: Path, topics: set[str], synth_clock: bool) -> Iterator[tuple[int, str, bytes]]:
    """(log time [ns], topic, CDR bytes) in log-time order; with ``synth_clock`` a Clock
    message of the log time before every message that advances it."""
    from rosbags.rosbag2 import Reader

    from nsb_transport.bag.types import CLOCK, FixedLayout, default_message, default_typestore, fixed_paths

    clock_layout = None
    if synth_clock:
        store = default_typestore()
        clock_layout = FixedLayout(store, CLOCK, default_message(store, CLOCK), fixed_paths(CLOCK))
    last_ns = -1
    with Reader(bag_dir) as reader:
        connections = [c for c in reader.connections if c.topic in topics]
        for connection, time_ns, raw in reader.messages(connections=connections) if connections else ():
            if clock_layout is not None and time_ns > last_ns:
                yield time_ns, CLOCK_TOPIC, bytes(clock_layout.pack(divmod(time_ns, _NS_PER_S)))
            last_ns = max(last_ns, time_ns)
            yield time_ns, connection.topic, bytes(raw)


def latched_topics(bag_dir: Path) -> set[str]:
    """Topics of ``bag_dir`` whose every recorded publisher offered transient-local durability."""
    from rosbags.interfaces import QosDurability
    from rosbags.rosbag2 import Reader

    with Reader(bag_dir) as reader:
        profiles: dict[str, list] = {}
        for connection in reader.connections:
            profiles.setdefault(connection.topic, []).extend(connection.ext.offered_qos_profiles)
    return {
        topic
        for topic, offered in profiles.items()
        if offered and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offered)
    }


def play(
    node: object,
    bag_dir: Path,
    topics: dict[str, str],
    *,
    rate: float = 1.0,
    synth_clock: bool = False,
    wait_subscribers_s: float = 0.0,
    loop: bool = False,
) -> Playback:
    """Publish ``topics`` (topic -> type) of ``bag_dir`` from the rclpy ``node`` (see the module
    docstring); ``synth_clock`` adds generated /clock messages. Returns after one pass (or, with
    ``loop``, never: stop it with KeyboardInterrupt / ExternalShutdownException)."""
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from nsb_ros.recorder import message_class

    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=PUBLISHER_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
    latched_qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    latched = latched_topics(bag_dir)
    all_topics = dict(topics)
    if synth_clock:
        all_topics[CLOCK_TOPIC] = CLOCK_TYPE
    publishers = {
        t: node.create_publisher(message_class(typename), t, latched_qos if t in latched else qos)
        for t, typename in all_topics.items()
    }
    deadline = time.monotonic() + wait_subscribers_s
    while time.monotonic() < deadline and any(p.get_subscription_count() == 0 for p in publishers.values()):
        time.sleep(0.01)
    counts = dict.fromkeys(all_topics, 0)
    while True:
        lateness = []
        start_wall = None
        first_ns = 0
        for time_ns, topic, raw in _messages(bag_dir, set(topics), synth_clock):
            if start_wall is None:
                start_wall, first_ns = time.monotonic(), time_ns
            due = start_wall + (time_ns - first_ns) * 1e-9 / rate
            delay = due - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)
            lateness.append(time.monotonic() - due)
            publishers[topic].publish(raw)
            counts[topic] += 1
        duration = 0.0 if start_wall is None else time.monotonic() - start_wall
        if not loop:
            # Reliable delivery of the last messages before the node goes (Fast DDS may take
            # a heartbeat period, up to seconds, to collect the acknowledgements).
            for publisher in publishers.values():
                publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
            return Playback(counts, np.asarray(lateness), duration)


def _check(args: argparse.Namespace, bag_dir: Path, run_dir: Path) -> int:
    from nsb_ros.replay_check import check_controller
    from nsb_transport.bag.types import BagError
    from nsb_transport.scenario import ScenarioError, load_scenario

    scenario_path = Path(args.scenario) if args.scenario else run_dir / "scenario.yaml"
    try:
        scenario = load_scenario(scenario_path)
        result = check_controller(scenario, bag_dir)
    except (ScenarioError, BagError, FileNotFoundError) as exc:
        print(f"nsb-transport replay: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    ok = result.max_abs_diff <= args.tolerance
    print(
        f"controller check: {len(result.times_s)} controller steps, {result.v_c_recorded.shape[1]} vehicles, "
        f"{result.exact_inputs} with inputs sampled at the step"
    )
    print(
        f"largest |v_c difference|: {result.max_abs_diff:.3e} ({_COMPONENTS[result.worst_component]} of "
        f"uav{result.worst_vehicle} at t = {result.worst_time_s:.3f} s); tolerance {args.tolerance:g}: "
        f"{'ok' if ok else 'FAILED'}"
    )
    return EXIT_OK if ok else EXIT_CHECKS_FAILED


def run(args: argparse.Namespace) -> int:
    """Run ``nsb-transport replay`` with parsed ``args``; returns the exit status."""
    try:
        bag_dir = find_bag(args.run_dir)
    except FileNotFoundError as exc:
        print(f"nsb-transport replay: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    run_dir = Path(args.run_dir) if bag_dir != Path(args.run_dir) else bag_dir.parent
    if args.check_controller:
        return _check(args, bag_dir, run_dir)

    from nsb_ros.replay_check import bag_topics
    from nsb_transport.bag.types import BagError

    try:
        present = bag_topics(bag_dir)
    except BagError as exc:
        print(f"nsb-transport replay: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    wanted = list(present) if args.topics is None else list(dict.fromkeys(args.topics))
    unknown = [t for t in wanted if t not in present]
    if unknown:
        print(
            f"nsb-transport replay: bag {bag_dir} has no topic(s) {unknown}; it has {sorted(present)}",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    has_clock = CLOCK_TOPIC in present
    if args.clock and has_clock:
        wanted.append(CLOCK_TOPIC)
    elif not args.clock:
        wanted = [t for t in wanted if t != CLOCK_TOPIC]
    topics = {t: present[t] for t in dict.fromkeys(wanted)}
    if args.live:
        return _serve_live(args, bag_dir, topics)
    return _publish(args, bag_dir, topics, synth_clock=args.clock and not has_clock)


def _serve_live(args: argparse.Namespace, bag_dir: Path, topics: dict[str, str]) -> int:
    from rosbags.rosbag2 import ReaderError

    from nsb_transport.live import LiveViewError
    from nsb_transport.live.replay import serve_bag

    wait_s = math.inf if args.wait_subscribers is None else args.wait_subscribers
    try:
        counts = serve_bag(
            bag_dir, topics, port=args.live_port, rate=args.rate, loop=args.loop, wait_s=wait_s,
            stream=sys.stderr,
        )  # fmt: skip
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except (LiveViewError, ReaderError) as exc:
        print(f"nsb-transport replay: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"served {sum(counts.values())} messages on {len(counts)} topics")
    return EXIT_OK


def _publish(args: argparse.Namespace, bag_dir: Path, topics: dict[str, str], *, synth_clock: bool) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rosbags.rosbag2 import ReaderError

    from nsb_transport.bag.types import BagError

    rclpy.init(domain_id=args.domain_id)
    node = rclpy.create_node("replay")
    try:
        result = play(
            node,
            bag_dir,
            topics,
            rate=args.rate,
            synth_clock=synth_clock,
            wait_subscribers_s=2.0 if args.wait_subscribers is None else args.wait_subscribers,
            loop=args.loop,
        )
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_INTERRUPTED
    except (BagError, ReaderError, ImportError, OSError, ValueError) as exc:
        print(f"nsb-transport replay: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    late = result.lateness_s
    total = sum(result.counts.values())
    summary = f"published {total} messages on {len(result.counts)} topics in {result.duration_s:.2f} s"
    if late.size:
        summary += (
            f"; lateness p50 {1e3 * np.percentile(late, 50):.2f} ms,"
            f" p99 {1e3 * np.percentile(late, 99):.2f} ms, max {1e3 * late.max():.2f} ms"
        )
    print(summary)
    return EXIT_OK
