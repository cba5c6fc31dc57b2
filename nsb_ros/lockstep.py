"""Topics, QoS, the controller schedule and the lockstep protocol of the node graph.

Lockstep protocol (``mode:=lockstep``, the default). Time advances in adaptation periods of
``steps_per_tick`` physics steps (2 ms at the default ``adaptation.rate_hz``); period k starts at
t_k = (k * steps_per_tick) * physics_step_s, the testbed's own time arithmetic. Every node knows
the controller schedule (``nsb_transport.engine.Schedule``: the first period at or after
j / ``controller.rate_hz``, the embedded loop's rule; every node reads the rates from the
scenario file, ``Scenario.rates``). For each period the simulator (a transport over the
``LoopEngine``, which says what is due)

1. publishes, stamped with the sim time they describe: the LiDAR clouds of every vehicle when a
   scan was taken since the previous period (stamp: the scan's time, <= t_k); every vehicle's
   ``state_compact`` (t_k); when the controller is due at t_k, the same states on
   ``state_telemetry`` (the controller's link: it is not woken by the adaptation-rate states);
   when the controller is due or a recording sample is due, every ``cable_force_reading`` and
   ``/payload/state`` (t_k); the viewer copies and markers at their
   rates; ``/clock`` at its own rate (``clock_hz``); and, only when the controller is due, last
   ``/lockstep/tick`` (LockstepTick: t_k, k, controller_due, scan_stamp = stamp of the newest
   scans);
2. the controller node, on a tick, waits until it holds every vehicle's state and cable-force
   reading of stamp t_k, the payload state of t_k and, when scan_stamp is newer than the scans
   it consumed, every vehicle's cloud of that stamp; it runs the NSB controller at t_k and
   publishes every ``/uav{i}/cmd_vel`` and ``/controller/status`` stamped t_k;
3. adaptation node i, on its ``state_compact`` of t_k, answers at once when the controller is
   not due at t_k (keeping the last v_c), otherwise once its ``cmd_vel`` of t_k is there; it
   runs its adapter with dt = one period and publishes ``/uav{i}/servo_cmd`` stamped t_k;
4. the simulator waits for every ``servo_cmd`` of stamp t_k and, when the controller was due,
   ``/controller/status`` of t_k (for the metrics and the end-of-path check); then it holds the
   commands over the period's physics steps and goes on with period k + 1.

So a period between controller ticks costs one message per vehicle each way. The fixed-size
messages travel as CDR bytes (``nsb_ros.wire``): built from a template and read with ``struct``,
no rclpy message objects on the 500 Hz path. Messages are matched by their stamp (integer
nanoseconds), never by arrival order: DDS orders messages within a topic, not across topics.
Every topic is reliable with a deep keep-last history (``graph_qos``), so nothing is dropped
while a node is busy. The schedule and the samples are the embedded loop's (``nsb_transport.engine``),
so a lockstep run computes and records the same numbers as the embedded runner.

Real time (``mode:=realtime``): the simulator paces the periods to the wall clock (a period's
commands are due one period after its states) and applies, at each period, the newest servo
commands it holds (late ones late); the adaptation nodes answer every state as it arrives with
their newest v_c; the controller runs on each tick at once on its newest inputs. In both modes
the last message of the run is a LockstepTick with ``final`` set (the controller exits on it; an
adaptation node, which takes no ticks, once the simulator's state publisher is gone).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from nsb_ros.run_id import without_run_namespace

MODES = ("lockstep", "realtime")
QOS_DEPTH = 1000  # messages kept per topic and endpoint: 2 s of a 500 Hz topic

TICK_TOPIC = "/lockstep/tick"
CLOCK_TOPIC = "/clock"
PAYLOAD_TOPIC = "/payload/state"
STATUS_TOPIC = "/controller/status"
MARKERS_TOPIC = "/markers"
VIEWER_TOPICS = ("/tf", "/tf_static", MARKERS_TOPIC, "/scene")  # nsb_transport.bag.scene.TOPICS
EVENTS_TOPIC = "/sim/events"

SIM_NODE = "/sim"
CONTROLLER_NODE = "/controller"
RECORDER_NODE = "/recorder"


def vehicle_topic(i: int, name: str) -> str:
    """Topic ``name`` of vehicle ``i`` (from 1): ``/uav{i}/{name}``."""
    return f"/uav{i}/{name}"


def adaptation_node_name(i: int) -> str:
    """Fully qualified name of vehicle ``i``'s adaptation node: ``/uav{i}/adaptation``."""
    return f"/uav{i}/adaptation"


def graph_qos(depth: int = QOS_DEPTH) -> QoSProfile:
    """Reliable, volatile, keep-last ``depth``: the QoS of every topic of the graph."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def latched_qos() -> QoSProfile:
    """Reliable, transient local, keep-last 1: the latched topics (/tf_static, /scene), as tf2's
    static broadcaster publishes; a late subscriber gets the newest message."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def subscriptions_of(node_name: str, n_vehicles: int) -> list[str]:
    """Topics the graph's node ``node_name`` (with or without its run's namespace) subscribes
    (what the simulator waits for)."""
    node_name = without_run_namespace(node_name)
    if node_name == CONTROLLER_NODE:
        topics = [TICK_TOPIC, PAYLOAD_TOPIC]
        for i in range(1, n_vehicles + 1):
            topics += [
                vehicle_topic(i, t) for t in ("state_telemetry", "cable_force_reading", "lidar/points")
            ]
        return topics
    for i in range(1, n_vehicles + 1):
        if node_name == adaptation_node_name(i):
            return [vehicle_topic(i, t) for t in ("state_compact", "cmd_vel", "cable_force_reading")]
    return []


def graph_topics(n_vehicles: int) -> list[str]:
    """Every topic the graph publishes (what a recorder must have subscribed before the start)."""
    topics = [CLOCK_TOPIC, TICK_TOPIC, PAYLOAD_TOPIC, STATUS_TOPIC, *VIEWER_TOPICS]
    for i in range(1, n_vehicles + 1):
        topics += [
            vehicle_topic(i, t)
            for t in (
                "state",
                "state_compact",
                "state_telemetry",
                "cable_force",
                "cable_force_reading",
                "lidar/points",
                "cmd_vel",
                "servo_cmd",
            )
        ]
    return topics


def missing_subscriptions(node: Node, wanted: Iterable[tuple[str, str]]) -> list[tuple[str, str]]:
    """The (node, topic) pairs of ``wanted`` whose node has no subscription on the topic yet, as
    the graph seen from ``node`` tells."""
    missing = []
    cache: dict[str, set[str]] = {}
    for node_name, topic in wanted:
        if topic not in cache:
            cache[topic] = {
                (info.node_namespace.rstrip("/") + "/" + info.node_name)
                for info in node.get_subscriptions_info_by_topic(topic)
            }
        if node_name not in cache[topic]:
            missing.append((node_name, topic))
    return missing


def wait_for_graph(
    node: Node,
    executor: object,
    wanted: list[tuple[str, str]],
    publishers: list[str],
    timeout_s: float,
    settle_s: float = 0.3,
    matched: Iterable[tuple[str, Callable[[], int], int]] = (),
) -> None:
    """Spin ``executor`` until every (node, topic) of ``wanted`` is subscribed, every topic of
    ``publishers`` has a publisher and every (label, count, expected) of ``matched`` has
    ``count() >= expected`` (matched endpoints of the node's own publishers and subscriptions:
    a message sent before its reader matched is lost), then ``settle_s`` [s] more; TimeoutError
    after ``timeout_s`` [s] (wall time) naming what is missing."""
    deadline = time.monotonic() + timeout_s
    matched = list(matched)
    while True:
        missing = missing_subscriptions(node, wanted)
        silent = [t for t in publishers if node.count_publishers(t) == 0]
        unmatched = [label for label, count, expected in matched if count() < expected]
        if not missing and not silent and not unmatched:
            break
        if time.monotonic() > deadline:
            raise TimeoutError(
                f"the node graph did not come up within {timeout_s:g} s: missing subscriptions "
                f"{missing[:6]}{' ...' if len(missing) > 6 else ''}, topics without publisher {silent}, "
                f"endpoints not matched {unmatched[:6]}"
            )
        executor.spin_once(timeout_sec=0.05)
    end = time.monotonic() + settle_s
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)


def awaited_subscriptions(node_names: list[str], n_vehicles: int) -> list[tuple[str, str]]:
    """(node, topic) of every subscription the waited-for nodes ``node_names`` must have."""
    wanted = []
    for name in node_names:
        recorder = without_run_namespace(name) == RECORDER_NODE
        topics = graph_topics(n_vehicles) if recorder else subscriptions_of(name, n_vehicles)
        wanted += [(name, t) for t in topics]
    return wanted


def publishers_of(node_names: list[str], n_vehicles: int) -> set[str]:
    """Topics the simulator subscribes that the waited-for nodes ``node_names`` publish."""
    node_names = [without_run_namespace(name) for name in node_names]
    topics = {STATUS_TOPIC, *(vehicle_topic(i, "cmd_vel") for i in range(1, n_vehicles + 1))}
    topics = topics if CONTROLLER_NODE in node_names else set()
    for i in range(1, n_vehicles + 1):
        if adaptation_node_name(i) in node_names:
            topics.add(vehicle_topic(i, "servo_cmd"))
    return topics


def wait_for_nodes(
    node: Node, executor: object, node_names: list[str], n_vehicles: int, timeout_s: float
) -> None:
    """The simulator's start: ``wait_for_graph`` for the nodes ``node_names``, with the
    simulator's own endpoints matched (its publishers by every waited-for subscriber, its
    command subscriptions by their publisher)."""
    wanted = awaited_subscriptions(node_names, n_vehicles)
    publishers = [vehicle_topic(i, "servo_cmd") for i in range(1, n_vehicles + 1)]
    if CONTROLLER_NODE in [without_run_namespace(name) for name in node_names]:
        publishers.append(STATUS_TOPIC)
    readers: dict[str, int] = {}
    for _, topic in wanted:
        readers[topic] = readers.get(topic, 0) + 1
    matched = [
        (pub.topic_name, pub.get_subscription_count, readers[pub.topic_name])
        for pub in node.publishers
        if pub.topic_name in readers
    ]
    served = publishers_of(node_names, n_vehicles)
    matched += [
        (sub.topic_name, sub.get_publisher_count, 1) for sub in node.subscriptions if sub.topic_name in served
    ]
    wait_for_graph(node, executor, wanted, publishers, timeout_s, matched=matched)


# The in-process recorder's messages are taken at most every this much wall time [s], before the
# simulator waits: each rcl wait costs ~2 us per entity waited on, and the recorder has ~45.
RECORDER_POLL_S = 0.002


def run_with_recorder(sim: Node, recorder: Node | None, executor: object, drain_s: float) -> int:
    """``sim.run(executor)`` (its exit status) with ``recorder`` (a ``RecorderNode`` or None) in
    the same process: polled (``PollingExecutor``), drained for ``drain_s`` [s] of wall time after
    the run while rclpy's context is up, and closed whatever happens (complete unless an error
    other than a signal ended the run)."""
    if recorder is None:
        return sim.run(executor)
    executor.remove_node(recorder)
    executor = PollingExecutor(executor, recorder, RECORDER_POLL_S)
    complete = False
    try:
        status = sim.run(executor)
        end = time.monotonic() + drain_s
        while sim.context.ok() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        complete = True
        return status
    except KeyboardInterrupt:
        complete = True  # a signal is how a recording ends
        raise
    finally:
        counts = recorder.close(complete=complete)
        sim.get_logger().info(f"recorded {counts['messages']} messages into {recorder.bag_dir}")


class PollingExecutor:
    """``executor`` whose ``spin_once`` first takes the messages of ``polled`` (its own wait
    set, timeout 0) when ``poll_s`` [s] of wall time have passed since the last take (the
    in-process recorder: its many subscriptions are then not in every wait of the simulator)."""

    def __init__(self, executor: object, polled: Node, poll_s: float) -> None:
        from nsb_ros.wait_set_executor import WaitSetExecutor

        self._executor = executor
        self._polled = WaitSetExecutor()
        self._polled.add_node(polled)
        self._poll_s = poll_s
        self._next_s = 0.0

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """``spin_once`` of the executor, after a take of the polled node's messages if due."""
        now = time.monotonic()
        if now >= self._next_s:
            self._next_s = now + self._poll_s
            self._polled.spin_once(timeout_sec=0.0)
        self._executor.spin_once(timeout_sec)
