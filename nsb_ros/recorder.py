"""Recorder node: every topic of the graph into a rosbag2 MCAP bag, with no message lost.

Raw subscriptions (``raw=True``: the CDR bytes, never deserialised) under the EventsExecutor
hand each message to ``RunBagWriter.write_serialized``, so any message type works without code:
the type name comes from the graph, the Python class (needed to subscribe) is imported from its
package, and types the bag's type store lacks are registered from their installed ``.msg`` file.

Topics are discovered as they appear (graph poll on a steady-clock timer). A topic is
subscribed once it has a publisher, with QoS matching its publishers: reliable unless one of them
is best-effort, transient-local when all of them are (latched topics), keep-last ``qos_depth``.
The bag records the QoS each publisher offers (``offered_qos``), as ``ros2 bag record`` does.

Log (bag) time of a message, decided here: its header stamp when the type starts with a
``std_msgs/Header`` (every stamped message: the sim time it describes, as the embedded runner's
bag has it), the clock value for ``rosgraph_msgs/Clock``, otherwise the receive time on the
node's clock (sim time from /clock with ``use_sim_time:=true``). Parameter ``log_time:=receive``
uses the receive time for every message.

On SIGINT / SIGTERM (or any exception) the bag is closed readable and the received counts are
written next to it, ``<bag_dir>_counts.json``; every ``FLUSH_PERIOD_S`` what was received is put
on disk as whole chunks, for ``nsb-transport recover`` after a ``kill -9``::

    {"bag": ..., "complete": true, "counts": {topic: n}, "types": {topic: type},
     "skipped": {topic: reason}, "messages": total, "wall_time_s": ..., "messages_per_s": ...}

Parameters: ``bag_dir`` (string, required, must not exist), ``n_vehicles`` (int, 1),
``topics`` (string array: only these; default all), ``topic_regex`` (string: only topics it
fully matches; default all), ``exclude_regex`` (string, default ``/rosout|/parameter_events``),
``qos_depth`` (int, 1000), ``discovery_period_s`` (float, 0.1 s wall time), ``compression``
(``zstd`` or ``none``), ``log_time`` (``stamp`` or ``receive``), ``counts_file`` (string,
default ``<bag_dir>_counts.json``), ``live_port`` (int, 0: off; else every recorded message is
also served to Foxglove on 127.0.0.1:``live_port``, ``nsb_transport.live``), ``vehicle_kinds``
(string array, one kind per vehicle; default all X-Cell) and ``run_id`` (string, ""): what the
bag's metadata says of the run.
"""

from __future__ import annotations

import importlib
import json
import os
import re
import struct
import sys
import time
from pathlib import Path

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import (
    Nodetype,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.typesys import TypesysError, get_types_from_msg
from rosbags.typesys.store import Typestore

from nsb_ros.node_main import error_message, watch_launcher
from nsb_transport.bag.types import BagError, make_typestore
from nsb_transport.bag.writer import RunBagWriter
from nsb_transport.faults import fault_message

HEADER = "std_msgs/msg/Header"
CLOCK = "rosgraph_msgs/msg/Clock"
DEFAULT_EXCLUDE = "/rosout|/parameter_events"
LOG_TIMES = ("stamp", "receive")
# Wall time [s] between two flushes of the bag to disk: at most this much recording is lost when
# the recorder's process is killed (-9) and the bag recovered (``nsb-transport recover``).
FLUSH_PERIOD_S = 1.0
_STAMP = {1: struct.Struct("<iI"), 0: struct.Struct(">iI")}  # CDR encapsulation byte 1 -> order
_NS_PER_S = 1_000_000_000


def counts_path(bag_dir: Path | str) -> Path:
    """Where the recorder writes its per-topic counts for ``bag_dir``: ``<bag_dir>_counts.json``."""
    bag_dir = Path(bag_dir)
    return bag_dir.with_name(f"{bag_dir.name}_counts.json")


def message_class(typename: str) -> type:
    """The rclpy message class of ``'pkg/msg/Name'``; ImportError if its package is not built."""
    package, kind, name = typename.split("/")
    module = importlib.import_module(f"{package}.{kind}")
    try:
        return getattr(module, name)
    except AttributeError:
        raise ImportError(f"{package}.{kind} has no type {name}") from None


def _msg_file(typename: str) -> Path | None:
    package, kind, name = typename.split("/")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in [*prefixes, sys.prefix]:
        candidate = Path(prefix) / "share" / package / kind / f"{name}.msg"
        if candidate.is_file():
            return candidate
    return None


def _references(desc: tuple) -> list[str]:
    nodetype, inner = desc
    if nodetype == Nodetype.NAME:
        return [inner]
    if nodetype in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        return _references(inner[0])
    return []


def ensure_type(store: Typestore, typename: str) -> None:
    """Register ``typename`` (and the types it refers to) in ``store`` from the installed
    ``share/<pkg>/msg/<Name>.msg`` files; BagError if a definition cannot be found or parsed."""
    pending, types = [typename], {}
    while pending:
        name = pending.pop()
        if name in store.fielddefs or name in types:
            continue
        path = _msg_file(name)
        if path is None:
            raise BagError(f"message type {name} is unknown and no {name}.msg is installed")
        try:
            parsed = get_types_from_msg(path.read_text(encoding="utf-8"), name)
        except (TypesysError, ValueError) as exc:
            raise BagError(f"{path}: does not parse: {exc}") from exc
        types.update(parsed)
        pending += [
            ref for _, (_, fields) in parsed.items() for _, desc in fields for ref in _references(desc)
        ]
    try:
        store.register(types)
    except TypesysError as exc:
        raise BagError(f"cannot register {sorted(types)}: {exc}") from exc


def offered_qos(profile: QoSProfile) -> Qos:
    """rosbags' form of a publisher's QoS profile as the graph reports it (rclpy's policies
    have rmw's values, as rosbags' enums)."""

    def time(duration: Duration) -> QosTime:
        return QosTime(*divmod(duration.nanoseconds, _NS_PER_S))

    return Qos(
        QosHistory(int(profile.history)),
        profile.depth,
        QosReliability(int(profile.reliability)),
        QosDurability(int(profile.durability)),
        time(profile.deadline),
        time(profile.lifespan),
        QosLiveliness(int(profile.liveliness)),
        time(profile.liveliness_lease_duration),
        profile.avoid_ros_namespace_conventions,
    )


def _stamped(store: Typestore, typename: str) -> bool:
    """Whether the CDR body starts with a builtin_interfaces/Time (a header's or the clock's)."""
    fields = store.fielddefs[typename][1]
    return typename == CLOCK or (bool(fields) and fields[0][1] == (Nodetype.NAME, HEADER))


class RecorderNode(Node):
    """The recorder; keyword arguments set its parameters (they win over ``--ros-args``), e.g.
    ``RecorderNode(bag_dir='/tmp/run/bag', n_vehicles=4)``. Spin it (any executor), then call
    ``close()``: it finishes the bag and writes the counts file."""

    def __init__(
        self, node_name: str = "recorder", *, context: rclpy.Context | None = None, **parameters
    ) -> None:
        super().__init__(
            node_name,
            context=context,
            parameter_overrides=[Parameter(k, value=v) for k, v in parameters.items()],
        )
        bag_dir = self.declare_parameter("bag_dir", "").value
        if not bag_dir:
            raise ValueError("recorder_node: parameter bag_dir is required (the bag directory to create)")
        n_vehicles = self.declare_parameter("n_vehicles", 1).value
        topics = self.declare_parameter("topics", Parameter.Type.STRING_ARRAY).value
        topic_regex = self.declare_parameter("topic_regex", "").value
        exclude_regex = self.declare_parameter("exclude_regex", DEFAULT_EXCLUDE).value
        self.qos_depth = self.declare_parameter("qos_depth", 1000).value
        discovery_period_s = self.declare_parameter("discovery_period_s", 0.1).value
        compression = self.declare_parameter("compression", "zstd").value
        self.log_time = self.declare_parameter("log_time", "stamp").value
        counts_file = self.declare_parameter("counts_file", "").value
        live_port = self.declare_parameter("live_port", 0).value
        kinds = self.declare_parameter("vehicle_kinds", Parameter.Type.STRING_ARRAY).value
        run_id = self.declare_parameter("run_id", "").value
        if self.log_time not in LOG_TIMES:
            raise ValueError(
                f"recorder_node: parameter log_time must be one of {LOG_TIMES}, got {self.log_time!r}"
            )
        if self.qos_depth < 1:
            raise ValueError(f"recorder_node: parameter qos_depth must be >= 1, got {self.qos_depth}")
        if not discovery_period_s > 0.0:
            raise ValueError(
                f"recorder_node: parameter discovery_period_s must be > 0 [s], got {discovery_period_s}"
            )
        self.topics = set(topics) if topics else None
        try:
            self.topic_regex = re.compile(topic_regex) if topic_regex else None
            self.exclude_regex = re.compile(exclude_regex) if exclude_regex else None
        except re.error as exc:
            raise ValueError(
                f"recorder_node: parameter topic_regex / exclude_regex is not a regex: {exc}"
            ) from exc
        self.bag_dir = Path(bag_dir)
        self.counts_file = Path(counts_file) if counts_file else counts_path(self.bag_dir)
        self.store = make_typestore()
        self.live = _live_view(self.store, live_port)
        self.writer = RunBagWriter(
            self.bag_dir, n_vehicles, compression=compression, typestore=self.store,
            kinds=list(kinds) if kinds else None, run_id=run_id,
        ).open()  # fmt: skip
        if self.live is not None:
            self.writer.add_sink(self.live)
        self.counts: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self.skipped: dict[str, str] = {}
        self._raw_subscriptions: list = []
        self._started_wall = time.monotonic()
        self._closed: dict | None = None  # what close() returned
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery = self.create_timer(discovery_period_s, self.discover, clock=steady)
        self._flush = self.create_timer(FLUSH_PERIOD_S, self.writer.flush, clock=steady)
        self.discover()

    def wanted(self, topic: str) -> bool:
        """Whether ``topic`` is to be recorded (topic list, regex, exclusions)."""
        if self.topics is not None:
            return topic in self.topics
        if self.exclude_regex is not None and self.exclude_regex.fullmatch(topic):
            return False
        return self.topic_regex is None or self.topic_regex.fullmatch(topic) is not None

    def discover(self) -> None:
        """Subscribe every wanted topic that has a publisher and is not subscribed yet."""
        for topic, typenames in self.get_topic_names_and_types():
            if topic in self.types or topic in self.skipped or not self.wanted(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            typename = typenames[0]
            if len(typenames) > 1:
                self.get_logger().warning(f"{topic} has several types {typenames}: recording {typename}")
            try:
                ensure_type(self.store, typename)
                msg_type = message_class(typename)
                self.writer.declare_topic(topic, typename, [offered_qos(p.qos_profile) for p in publishers])
            except (BagError, ImportError, ValueError) as exc:
                self.skipped[topic] = f"{typename}: {exc}"
                self.get_logger().error(f"not recording {topic}: {self.skipped[topic]}")
                continue
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=self.qos_depth,
                reliability=ReliabilityPolicy.BEST_EFFORT
                if any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in publishers)
                else ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.TRANSIENT_LOCAL
                if all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
                else DurabilityPolicy.VOLATILE,
            )
            self.types[topic] = typename
            self.counts[topic] = 0
            callback = self._callback(topic, typename, _stamped(self.store, typename))
            self._raw_subscriptions.append(self.create_subscription(msg_type, topic, callback, qos, raw=True))
            self.get_logger().debug(f"recording {topic} ({typename})")

    def _callback(self, topic: str, typename: str, stamped: bool):
        writer, counts, clock = self.writer, self.counts, self.get_clock()
        by_stamp = stamped and self.log_time == "stamp"

        def on_message(data: bytes) -> None:
            if by_stamp:
                sec, nanosec = _STAMP[data[1] & 1].unpack_from(data, 4)
                time_ns = sec * _NS_PER_S + nanosec
            else:
                time_ns = clock.now().nanoseconds
            writer.write_serialized(time_ns, topic, typename, data)
            counts[topic] += 1

        return on_message

    def summary(self, complete: bool) -> dict:
        """What the counts file holds."""
        wall_s = time.monotonic() - self._started_wall
        total = sum(self.counts.values())
        return {
            "bag": str(self.bag_dir),
            "complete": complete,
            "counts": dict(self.counts),
            "types": dict(self.types),
            "skipped": dict(self.skipped),
            "messages": total,
            "wall_time_s": wall_s,
            "messages_per_s": total / wall_s if wall_s > 0.0 else 0.0,
        }

    def close(self, *, complete: bool = True) -> dict:
        """Stop recording, finish the bag (readable, ``complete`` in its metadata) and write the
        counts file; returns its content. Idempotent."""
        if self._closed is not None:
            return self._closed
        self.destroy_timer(self._discovery)
        self.destroy_timer(self._flush)
        for subscription in self._raw_subscriptions:
            self.destroy_subscription(subscription)
        summary = self.summary(complete)
        try:
            self.writer.close(complete=complete)
        except OSError as exc:  # the writer is stopped; its whole chunks stay for recover
            summary |= {"complete": False, "fault": fault_message(exc, f"the bag in {self.bag_dir}")}
        finally:
            if self.live is not None:
                self.live.close()
        try:
            temporary = self.counts_file.with_suffix(".json.tmp")
            temporary.write_text(json.dumps(summary, indent=2))
            temporary.replace(self.counts_file)
        except OSError as exc:
            self.get_logger().error(fault_message(exc, str(self.counts_file)))
        self._closed = summary
        return summary


def _live_view(store: Typestore, port: int) -> object | None:
    """The live view of the recorded messages on ``port`` (0: none), ``nsb_transport.live``."""
    if not port:
        return None
    from nsb_transport.live import LiveView, LiveViewError

    try:
        live = LiveView(store, port)
    except LiveViewError as exc:
        raise ValueError(f"recorder_node: parameter live_port: {exc}") from exc
    print(f"recorder_node: live view on {live.url}", file=sys.stderr)
    return live


def main(args: list[str] | None = None) -> int:
    """Console script ``recorder_node``: record until SIGINT / SIGTERM (exit 0; 2 on bad
    parameters or an existing bag directory)."""
    from rclpy.experimental import EventsExecutor

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    watch_launcher()
    rclpy.init(args=args)
    try:
        node = RecorderNode()
    except (ValueError, BagError, FileExistsError) as exc:
        print(error_message("recorder_node", exc), file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    # The EventsExecutor, not the nodes' WaitSetExecutor: an rcl wait costs ~2 us per entity, and
    # the recorder waits on ~45 subscriptions (measured: ~0.8 ms of CPU per 2 ms period under the
    # WaitSetExecutor, ~0.6 ms under this one).
    executor = EventsExecutor()
    executor.add_node(node)
    complete, fault = False, None
    try:
        # spin_once in a loop, not spin(): EventsExecutor.spin() of rclpy 7.1.6 never returns to
        # Python, so it ignores SIGINT / SIGTERM (and busy-waits when idle).
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        complete = True
    except (KeyboardInterrupt, ExternalShutdownException):
        complete = True  # a signal is how recording ends
    except OSError as exc:  # a write of the bag failed (disk full, permissions)
        fault = fault_message(exc, f"the bag in {node.bag_dir}")
    finally:
        summary = node.close(complete=complete)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    if fault is not None:
        print(f"recorder_node: {fault}", file=sys.stderr)
        return 1
    print(
        f"recorder_node: {summary['messages']} messages on {len(summary['counts'])} topics"
        f" into {node.bag_dir}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
