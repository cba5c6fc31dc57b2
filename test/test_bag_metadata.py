"""Bag metadata (issue 11, item 3): metadata.yaml of the project's bags holds what `ros2 bag record`
writes for the same messages. Checked against the MCAP file's own statistics (read with the
independent `mcap` package), against a bag that rosbags' own Writer writes from the same
messages, against the rosidl type hashes, and, for the QoS, against what a live ROS graph offers
the recorder."""

import os
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.metadata import dump_qos_v9

from nsb_transport.bag import BagError, RunBagWriter, default_typestore, read_run

N = 2
INFINITE = QosTime(9_223_372_036, 854_775_807)  # RMW_DURATION_INFINITE as rosbag2 writes it
# What `ros2 bag record` (Jazzy, rmw_fastrtps) records for a publisher of the graph's QoS
# (reliable, volatile, keep-last 1000): the graph does not report history and depth.
GRAPH_PUBLISHER = Qos(
    QosHistory.UNKNOWN,
    0,
    QosReliability.RELIABLE,
    QosDurability.VOLATILE,
    INFINITE,
    INFINITE,
    QosLiveliness.AUTOMATIC,
    INFINITE,
    False,
)
LATCHED = GRAPH_PUBLISHER._replace(durability=QosDurability.TRANSIENT_LOCAL)


def _metadata(bag_dir: Path) -> dict:
    return yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def _mcap(bag_dir: Path):
    """(summary, [(channel, log_time, data)] in file order) of the bag's one MCAP file."""
    (path,) = bag_dir.glob("*.mcap")
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        messages = [(c, m.log_time, m.data) for _, c, m in reader.iter_messages(log_time_order=False)]
    return summary, messages


def _write(bag_dir: Path) -> tuple[int, int, int]:
    """A run of every topic kind from 0.25 s to 3.0 s (single and batched writes, scans stamped
    before later states, > 1 MiB so chunks close), plus a recorded topic declared latched and
    one recorded topic with the default QoS. Returns (first, last) log time [ns] and the count."""
    rng = np.random.default_rng(3)
    times: list[int] = []
    with RunBagWriter(bag_dir, N) as writer:
        writer.declare_topic("/sim/latched", "std_msgs/msg/String", [LATCHED])
        for k in range(1, 13):
            t = 0.25 * k
            writer.write_clock(t)
            writer.write_vehicle_states(
                t,
                rng.normal(size=(N, 3)),
                rng.normal(size=(N, 4)),
                rng.normal(size=(N, 3)),
                rng.normal(size=(N, 3)),
            )
            times += [round(t * 1e9)] * (1 + N)
            for i in range(1, N + 1):
                writer.write_cmd_vel(t, i, rng.normal(size=4))
                writer.write_actuator_cmd(t, i, rng.normal(size=5))
                points = rng.normal(size=(3000, 3)).astype(np.float32)  # 72 kB a cloud
                scan_t = t - 0.2  # a scan describes a moment before the states written with it
                writer.write_scan(scan_t, i, points, np.ones(3000), np.zeros(3000), np.zeros(3000))
                times += [round(t * 1e9)] * 2 + [round(scan_t * 1e9)]
            writer.write_payload_state(t, rng.normal(size=3), rng.normal(size=3))
            writer.write_cable_forces(t, rng.normal(size=(N, 3)), np.ones(N), np.ones(N))
            writer.write_markers(t, rng.normal(size=(N, 5, 3)), np.zeros(3), 0.4)
            times += [round(t * 1e9)] * (2 + 2 * N)
        batch = 3.0 + 0.002 * np.arange(1, 6)
        writer.write_compact_states(batch, *(rng.normal(size=(5, N, w)) for w in (3, 3, 4, 3, 1, 1, 1, 3)))
        times += [round(t * 1e9) for t in batch for _ in range(N)]
        string = default_typestore().types["std_msgs/msg/String"]
        data = default_typestore().serialize_cdr(string("note"), "std_msgs/msg/String")
        writer.write_serialized(1_000_000_000, "/sim/latched", "std_msgs/msg/String", data)
        writer.write_serialized(2_000_000_000, "/sim/events", "std_msgs/msg/String", data)
        times += [1_000_000_000, 2_000_000_000]
    return min(times), max(times), len(times)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """The project's bag and the bag rosbags' own Writer writes from its messages, in the same
    order, with the same QoS and custom data."""
    tmp = tmp_path_factory.mktemp("metadata")
    ours = tmp / "ours" / "bag"
    first, last, count = _write(ours)
    summary, messages = _mcap(ours)
    store = default_typestore()
    reference = tmp / "reference" / "bag"
    writer = Writer(reference, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    ours_meta = _metadata(ours)
    for key, value in ours_meta["custom_data"].items():
        writer.set_custom_data(key, value)
    writer.open()
    connections = {}
    for cid in sorted(summary.channels):  # in the order the topics were added
        channel = summary.channels[cid]
        qos = [LATCHED] if channel.topic == "/sim/latched" else [GRAPH_PUBLISHER]
        name = summary.schemas[channel.schema_id].name
        connections[cid] = writer.add_connection(
            channel.topic, name, typestore=store, offered_qos_profiles=qos
        )
    for channel, time_ns, data in messages:
        writer.write(connections[channel.id], time_ns, data)
    writer.close()
    return ours, reference, (first, last, count)


def test_metadata_equals_the_mcap_statistics_and_what_was_written(bags):
    ours, _, (first, last, count) = bags
    meta = _metadata(ours)
    summary, _ = _mcap(ours)
    stats = summary.statistics
    assert (stats.message_start_time, stats.message_end_time, stats.message_count) == (first, last, count)
    assert meta["starting_time"]["nanoseconds_since_epoch"] == first == 50_000_000  # first scan
    assert meta["duration"]["nanoseconds"] == last - first == 2_960_000_000
    assert meta["message_count"] == count
    (file_info,) = meta["files"]
    assert file_info == {
        "path": "bag.mcap",
        "starting_time": {"nanoseconds_since_epoch": first},
        "duration": {"nanoseconds": last - first},
        "message_count": count,
    }
    assert meta["relative_file_paths"] == ["bag.mcap"]
    by_topic = {c.topic: stats.channel_message_counts.get(cid, 0) for cid, c in summary.channels.items()}
    assert {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]
    } == by_topic
    assert by_topic["/uav1/lidar/points"] == 12 and by_topic["/uav2/state_compact"] == 5
    assert summary.statistics.chunk_count > 1
    # The copy of metadata.yaml inside the MCAP file (what ros2 bag reindex falls back on).
    (path,) = ours.glob("*.mcap")
    with path.open("rb") as stream:
        (record,) = [m for m in make_reader(stream).iter_metadata() if m.name == "rosbag2"]
    assert yaml.safe_load(record.metadata["serialized_metadata"]) == meta
    # rosbags' own reader (and so AnyReader) takes its time range from metadata.yaml.
    run = read_run(ours, topics=["/clock"])
    assert (run.start_ns, run.duration_ns) == (first, last - first)


def test_metadata_equals_what_rosbags_writer_writes_for_the_same_messages(bags):
    ours, reference, _ = bags
    assert _metadata(ours) == _metadata(reference)  # every field, QoS and type hashes included
    ours_summary, ours_messages = _mcap(ours)
    reference_summary, reference_messages = _mcap(reference)
    assert ours_summary.statistics == reference_summary.statistics
    assert [(c.topic, t, d) for c, t, d in ours_messages] == [
        (c.topic, t, d) for c, t, d in reference_messages
    ]
    # rosbags writes offered_qos_profiles into the channels; we also write topic_type_hash, as
    # rosbag2's MCAP plugin does.
    reference_channels = {c.topic: c.metadata for c in reference_summary.channels.values()}
    for channel in ours_summary.channels.values():
        assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert (
            channel.metadata["offered_qos_profiles"]
            == reference_channels[channel.topic]["offered_qos_profiles"]
        )


def test_qos_and_type_hashes_are_what_ros2_bag_record_writes(bags):
    ours, _, _ = bags
    meta = _metadata(ours)
    summary, _ = _mcap(ours)
    channels = {c.topic: c for c in summary.channels.values()}
    assert len(meta["topics_with_message_count"]) == len(channels) > 10
    graph_publisher = {
        "history": "unknown",
        "depth": 0,
        "reliability": "reliable",
        "durability": "volatile",
        "deadline": {"sec": 9_223_372_036, "nsec": 854_775_807},
        "lifespan": {"sec": 9_223_372_036, "nsec": 854_775_807},
        "liveliness": "automatic",
        "liveliness_lease_duration": {"sec": 9_223_372_036, "nsec": 854_775_807},
        "avoid_ros_namespace_conventions": False,
    }
    for entry in meta["topics_with_message_count"]:
        topic = entry["topic_metadata"]
        expected = (
            [{**graph_publisher, "durability": "transient_local"}]
            if topic["name"] == "/sim/latched"
            else [graph_publisher]
        )
        assert topic["offered_qos_profiles"] == expected, topic["name"]
        channel = channels[topic["name"]]
        assert yaml.safe_load(channel.metadata["offered_qos_profiles"]) == expected
        # The hash the type's rosidl build generated (what a publisher reports to a recorder).
        package, _, name = topic["type"].split("/")
        prefixes = [*filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)), sys.prefix]
        candidates = [Path(prefix, "share", package, "msg", f"{name}.json") for prefix in prefixes]
        generated = next(path for path in candidates if path.is_file())
        rihs01 = yaml.safe_load(generated.read_text())["type_hashes"][0]["hash_string"]
        assert topic["type_description_hash"] == channel.metadata["topic_type_hash"] == rihs01, topic["name"]


def test_the_runners_bag_spans_the_run(tmp_path):
    from nsb_transport.runner import run_scenario
    from nsb_transport.scenario import load_scenario

    scenario = tmp_path / "hover.yaml"
    scenario.write_text(
        "name: hover_metadata\nduration: 3.0\nvehicles:\n  count: 2\nformation:\n  side: 4.0\n"
        "rho: even\npath:\n  type: hover\n  point: [0.0, 0.0, 10.0]\n"
    )
    run_scenario(load_scenario(scenario), tmp_path / "run", progress_stream=None, plot=False)
    meta = _metadata(tmp_path / "run" / "bag")
    stats = _mcap(tmp_path / "run" / "bag")[0].statistics
    assert meta["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time == 0
    assert meta["duration"]["nanoseconds"] == stats.message_end_time == pytest.approx(3e9, abs=3e6)
    assert meta["message_count"] == stats.message_count


def test_the_recorder_writes_the_qos_its_publishers_offer(tmp_path):
    """A live graph: the recorder's metadata holds each publisher's offered QoS, and a publisher
    of the graph's QoS offers exactly what the embedded bags declare for every topic."""
    rclpy = pytest.importorskip("rclpy")
    from geometry_msgs.msg import TwistStamped
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from std_msgs.msg import String

    from nsb_ros.lockstep import graph_qos
    from nsb_ros.recorder import RecorderNode
    from nsb_transport.bag.writer import GRAPH_OFFERED_QOS

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=225 + os.getpid() % 7)
    try:
        recorder = RecorderNode(context=context, bag_dir=str(tmp_path / "bag"), topic_regex="/qos_test/.*")
        source = rclpy.create_node("qos_source", context=context)
        graph = source.create_publisher(TwistStamped, "/qos_test/cmd_vel", graph_qos())
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        twins = [source.create_publisher(String, "/qos_test/note", q) for q in (graph_qos(), latched)]
        executor = EventsExecutor(context=context)
        executor.add_node(recorder)
        for _ in range(200):  # discovery, at most ~10 s
            if graph.get_subscription_count() and all(p.get_subscription_count() for p in twins):
                break
            executor.spin_once(timeout_sec=0.05)
        for k in range(1, 11):
            message = TwistStamped()
            message.header.stamp.sec = k
            graph.publish(message)
            twins[k % 2].publish(String(data="x"))
        for _ in range(200):
            if recorder.counts.get("/qos_test/cmd_vel") == 10 and recorder.counts.get("/qos_test/note") == 10:
                break
            executor.spin_once(timeout_sec=0.05)
        recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    meta = _metadata(tmp_path / "bag")
    offered = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
        for t in meta["topics_with_message_count"]
    }
    assert (
        offered["/qos_test/cmd_vel"] == dump_qos_v9(list(GRAPH_OFFERED_QOS)) == dump_qos_v9([GRAPH_PUBLISHER])
    )
    assert sorted(offered["/qos_test/note"], key=lambda q: q["durability"]) == dump_qos_v9(
        [LATCHED, GRAPH_PUBLISHER]
    )
    stats = _mcap(tmp_path / "bag")[0].statistics
    assert meta["duration"]["nanoseconds"] == stats.message_end_time - stats.message_start_time > 0
    assert meta["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time


def test_declared_qos_must_come_before_the_first_message_and_keep_the_type(tmp_path):
    with RunBagWriter(tmp_path / "bag", 1) as writer:
        writer.write_clock(0.0)
        with pytest.raises(BagError, match="/clock: QoS declared after its first message"):
            writer.declare_topic("/clock", "rosgraph_msgs/msg/Clock", [LATCHED])
        with pytest.raises(BagError, match="/uav1/state has type nav_msgs/msg/Odometry"):
            writer.declare_topic("/uav1/state", "std_msgs/msg/String", [LATCHED])
        with pytest.raises(BagError, match="unknown message type"):
            writer.declare_topic("/x", "no_msgs/msg/Nothing", [LATCHED])
