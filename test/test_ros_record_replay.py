"""Recorder node and replay (issue 5, parts 5 and 6), across real processes over DDS.

Each test runs its ROS processes on its own ROS_DOMAIN_ID with LOCALHOST discovery and kills
whatever it started. No timing assertion beyond a loose pace bound of the --rate 2 replay.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from nsb_ros.recorder import counts_path
from nsb_ros.replay_check import check_controller
from nsb_transport import cli
from nsb_transport.bag.reader import read_run
from nsb_transport.bag.types import default_typestore
from nsb_transport.runner import run_scenario
from nsb_transport.scenario import load_scenario

pytest.importorskip("rclpy")

PROCESS_TIMEOUT_S = 30.0

# Publishes n messages per topic at hz (header stamps k * 2.5 ms), after the recorder has
# subscribed to every topic; writes the published counts to argv[1].
PUBLISHER = textwrap.dedent(
    """
    import json, sys, time
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import String

    out, n, hz = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node("test_publisher")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    types = {"/clock": Clock, "/uav1/cmd_vel": TwistStamped, "/uav1/state": Odometry,
             "/uav1/lidar/points": PointCloud2, "/note": String}
    pubs = {t: node.create_publisher(c, t, qos) for t, c in types.items()}
    end = time.monotonic() + 20.0
    while any(p.get_subscription_count() == 0 for p in pubs.values()) and time.monotonic() < end:
        time.sleep(0.01)
    print("start", flush=True)
    counts = dict.fromkeys(types, 0)
    t0 = time.monotonic()
    for k in range(n):
        delay = t0 + k / hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        ns = k * 2_500_000
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(ns, 1_000_000_000)
        twist = TwistStamped()
        twist.header.stamp = clock.clock
        twist.twist.linear.x, twist.twist.angular.z = float(k), -float(k)
        odom = Odometry()
        odom.header.stamp = clock.clock
        odom.header.frame_id, odom.child_frame_id = "world", "uav1/base_link"
        odom.pose.pose.position.x = 0.5 * k
        odom.pose.pose.orientation.w = 1.0
        cloud = PointCloud2()
        cloud.header.stamp = clock.clock
        cloud.height, cloud.width, cloud.point_step, cloud.row_step = 1, 10, 4, 40
        cloud.fields = [PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1)]
        cloud.data = bytes((k + j) % 256 for j in range(40))
        note = String(data=f"n{k}")
        for topic, msg in (("/clock", clock), ("/uav1/cmd_vel", twist), ("/uav1/state", odom),
                           ("/uav1/lidar/points", cloud), ("/note", note)):
            pubs[topic].publish(msg)
            counts[topic] += 1
    for p in pubs.values():
        p.wait_for_all_acked(Duration(seconds=5.0))
    json.dump(counts, open(out, "w"))
    """
)

# Subscribes (raw) to the topics of argv[1] (JSON topic -> type) until argv[2] messages came or
# argv[4] seconds passed; writes [topic, receive monotonic time, hex bytes] rows to argv[3].
SUBSCRIBER = textwrap.dedent(
    """
    import json, sys, time
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from nsb_ros.recorder import message_class

    spec, expected = json.load(open(sys.argv[1])), int(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("test_subscriber")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    got = []
    def callback(topic):
        return lambda data: got.append((topic, time.monotonic(), data.hex()))
    subs = [node.create_subscription(message_class(t), topic, callback(topic), qos, raw=True)
            for topic, t in spec.items()]
    executor = EventsExecutor()
    executor.add_node(node)
    end = time.monotonic() + float(sys.argv[4])
    while len(got) < expected and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    json.dump(got, open(sys.argv[3], "w"))
    """
)


def _ros_env(offset: int) -> dict[str, str]:
    """This process's environment (bootstrap variables included) on a domain of its own."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(20 + (os.getpid() % 40) * 5 + offset)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


@pytest.fixture
def processes():
    """Popen objects to kill at the end of the test, whatever happened."""
    started: list[subprocess.Popen] = []
    yield started
    for process in started:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=PROCESS_TIMEOUT_S)


def _start(processes: list, args: list[str], env: dict, **kwargs) -> subprocess.Popen:
    process = subprocess.Popen([sys.executable, *args], env=env, cwd=Path(__file__).parents[1], **kwargs)
    processes.append(process)
    return process


def _recorder(processes: list, bag_dir: Path, env: dict) -> subprocess.Popen:
    return _start(
        processes,
        ["-m", "nsb_ros.recorder", "--ros-args", "-p", f"bag_dir:={bag_dir}", "-p", "use_sim_time:=true"],
        env,
    )


def _mcap_messages(bag_dir: Path) -> dict[str, list]:
    """topic -> [(log time [ns], decoded message)] with the independent mcap + mcap_ros2 reader."""
    (mcap_file,) = bag_dir.glob("*.mcap")
    out: dict[str, list] = {}
    with open(mcap_file, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def test_recorder_counts_and_values_intact(tmp_path, processes):
    env = _ros_env(0)
    bag_dir = tmp_path / "bag"
    recorder = _recorder(processes, bag_dir, env)
    n = 400
    publisher = _start(processes, ["-c", PUBLISHER, str(tmp_path / "published.json"), str(n), "400"], env)
    assert publisher.wait(timeout=PROCESS_TIMEOUT_S) == 0
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=PROCESS_TIMEOUT_S) == 0

    published = json.loads((tmp_path / "published.json").read_text())
    counts = json.loads(counts_path(bag_dir).read_text())
    assert counts["complete"]
    assert counts["counts"] == published  # no message lost
    assert counts["types"]["/uav1/state"] == "nav_msgs/msg/Odometry"

    messages = _mcap_messages(bag_dir)
    assert {t: len(m) for t, m in messages.items()} == published
    for topic, rows in messages.items():
        rows.sort(key=lambda row: row[0])
        for k, (log_ns, msg) in enumerate(rows):
            if topic == "/note":
                assert msg.data == f"n{k}"  # no header: received in publishing order
                continue
            stamp = msg.clock if topic == "/clock" else msg.header.stamp
            assert log_ns == stamp.sec * 1_000_000_000 + stamp.nanosec == k * 2_500_000
            if topic == "/uav1/cmd_vel":
                assert (msg.twist.linear.x, msg.twist.angular.z) == (k, -k)
            elif topic == "/uav1/state":
                assert msg.pose.pose.position.x == 0.5 * k and msg.pose.pose.orientation.w == 1.0
                assert msg.child_frame_id == "uav1/base_link"
            elif topic == "/uav1/lidar/points":
                assert bytes(msg.data) == bytes((k + j) % 256 for j in range(40)) and msg.width == 10
    # The project's reader reads it too, with the header stamps as bag times.
    bag = read_run(bag_dir, topics=["/uav1/cmd_vel"])
    np.testing.assert_array_equal(bag["/uav1/cmd_vel"]["linear_m_s"][:, 0], np.arange(n))
    np.testing.assert_allclose(bag["/uav1/cmd_vel"].log_time_s, np.arange(n) * 2.5e-3, atol=1e-12)


def test_sigterm_mid_recording_leaves_a_readable_bag(tmp_path, processes):
    env = _ros_env(1)
    bag_dir = tmp_path / "bag"
    recorder = _recorder(processes, bag_dir, env)
    n = 2000
    publisher = _start(
        processes,
        ["-c", PUBLISHER, str(tmp_path / "published.json"), str(n), "200"],
        env,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert publisher.stdout.readline().strip() == "start"
    # Wait until the recorder has something (the discovery of all five topics is complete).
    with contextlib.suppress(subprocess.TimeoutExpired):
        publisher.wait(timeout=1.5)
    recorder.send_signal(signal.SIGTERM)
    assert recorder.wait(timeout=PROCESS_TIMEOUT_S) == 0
    publisher.kill()

    counts = json.loads(counts_path(bag_dir).read_text())["counts"]
    messages = _mcap_messages(bag_dir)
    assert {t: len(m) for t, m in messages.items()} == counts
    assert all(0 < c < n for c in counts.values())
    bag = read_run(bag_dir)
    assert bag.complete and len(bag["/uav1/state"]) == counts["/uav1/state"]


TINY_SCENARIO = """
name: tiny
duration: 2.0
vehicles:
  count: 3
  yaw: path
path:
  type: line
  start: [0.0, 0.0, 10.0]
  end: [40.0, 0.0, 10.0]
obstacles:
  - cylinder:
      center: [6.0, 6.0]
      radius: 0.5
      height: 25.0
record:
  states_hz: 500     # a state sample at every controller tick: the controller check is exact
  scans_hz: 10       # every scan
"""


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """A 2 s embedded run of three vehicles (about 9000 messages)."""
    root = tmp_path_factory.mktemp("tiny")
    scenario_file = root / "tiny.yaml"
    scenario_file.write_text(TINY_SCENARIO)
    result = run_scenario(load_scenario(scenario_file), root / "run", plot=False)
    assert result.error is None
    return root / "run"


def _fields_equal(a: object, b: object) -> bool:
    """Recursive equality of two rosbags messages (arrays by value)."""
    if hasattr(a, "__dataclass_fields__"):
        fields = a.__dataclass_fields__
        return type(a) is type(b) and all(_fields_equal(getattr(a, f), getattr(b, f)) for f in fields)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_fields_equal(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def test_replay_delivers_every_message_intact_in_order_at_rate(tiny_run, tmp_path, processes):
    env = _ros_env(2)
    from rosbags.rosbag2 import Reader

    store = default_typestore()
    recorded: dict[str, list] = {}
    types: dict[str, str] = {}
    with Reader(tiny_run / "bag") as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, time_ns, raw in reader.messages():
            recorded.setdefault(connection.topic, []).append((time_ns, bytes(raw)))
    total = sum(len(m) for m in recorded.values())
    (tmp_path / "topics.json").write_text(json.dumps(types))
    received_file = tmp_path / "received.json"
    spec = str(tmp_path / "topics.json")
    subscriber = _start(processes, ["-c", SUBSCRIBER, spec, str(total), str(received_file), "40"], env)
    replay = _start(
        processes,
        ["-m", "nsb_transport.cli", "replay", str(tiny_run), "--rate", "2", "--wait-subscribers", "20"],
        env,
        stdout=subprocess.DEVNULL,
    )
    assert replay.wait(timeout=PROCESS_TIMEOUT_S) == 0
    assert subscriber.wait(timeout=PROCESS_TIMEOUT_S) == 0
    rows = json.loads(received_file.read_text())
    assert len(rows) == total
    received: dict[str, list] = {}
    for topic, wall_s, data in rows:
        received.setdefault(topic, []).append((wall_s, bytes.fromhex(data)))
    assert set(received) == set(recorded)
    for topic, messages in recorded.items():
        got = received[topic]
        assert len(got) == len(messages), topic
        for (_, sent), (_, arrived) in zip(messages, got, strict=True):  # same order
            assert _fields_equal(
                store.deserialize_cdr(sent, types[topic]), store.deserialize_cdr(arrived, types[topic])
            ), topic
    # /clock arrived increasing, at half the sim pace (loose bounds: lateness is never negative).
    clock = [(wall, store.deserialize_cdr(raw, types["/clock"]).clock) for wall, raw in received["/clock"]]
    sim_s = np.array([c.sec + 1e-9 * c.nanosec for _, c in clock])
    wall_s = np.array([w for w, _ in clock])
    assert np.all(np.diff(sim_s) > 0.0)
    sim_span, wall_span = sim_s[-1] - sim_s[0], wall_s[-1] - wall_s[0]
    assert 0.9 * sim_span / 2 < wall_span < sim_span / 2 + 0.5


def test_replay_errors_exit_2(tiny_run, tmp_path):
    assert cli.main(["replay", str(tmp_path / "missing")]) == 2
    assert cli.main(["replay", str(tiny_run), "--topics", "/uav9/state"]) == 2
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    metadata = "rosbag2_bagfile_information: {version: 9, storage_identifier: mcap}"
    (corrupt / "metadata.yaml").write_text(metadata)
    (corrupt / "corrupt.mcap").write_bytes(b"not an mcap file")
    assert cli.main(["replay", str(corrupt)]) == 2
    assert cli.main(["replay", str(corrupt), "--check-controller"]) == 2


def test_controller_check_zero_when_unchanged_large_when_gain_changed(tiny_run, tmp_path):
    scenario = load_scenario(tiny_run / "scenario.yaml")
    same = check_controller(scenario, tiny_run / "bag")
    assert same.v_c_recorded.shape == (120, 3, 4)  # 2 s at 60 Hz, 3 vehicles
    assert np.abs(same.v_c_recorded).max() > 0.1  # the commands are not trivially zero
    assert same.max_abs_diff < 1e-6
    assert cli.main(["replay", str(tiny_run), "--check-controller"]) == 0

    changed = tmp_path / "changed.yaml"
    changed.write_text(TINY_SCENARIO + "controller:\n  formation_gain_m_s: 2.0\n")
    different = check_controller(load_scenario(changed), tiny_run / "bag")
    assert different.max_abs_diff > 1e-2
    assert cli.main(["replay", str(tiny_run), "--check-controller", "--scenario", str(changed)]) == 1


def test_replay_into_recorder_round_trip_with_project_types(tiny_run, tmp_path, processes):
    env = _ros_env(3)
    bag_dir = tmp_path / "bag"
    recorder = _recorder(processes, bag_dir, env)
    original = read_run(tiny_run / "bag")
    replay = _start(
        processes,
        ["-m", "nsb_transport.cli", "replay", str(tiny_run), "--rate", "4", "--wait-subscribers", "20"],
        env,
        stdout=subprocess.DEVNULL,
    )
    # The replay waits until every topic has a subscriber, i.e. the recorder discovered them all.
    assert replay.wait(timeout=PROCESS_TIMEOUT_S) == 0
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=PROCESS_TIMEOUT_S) == 0
    copy = read_run(bag_dir)
    assert {t: len(s) for t, s in copy.items()} == {t: len(s) for t, s in original.items()}
    for topic, series in original.items():
        assert copy[topic].msgtype == series.msgtype
        np.testing.assert_array_equal(copy[topic].stamp_s, series.stamp_s)
        if topic in ("/markers", "/scene", "/tf", "/tf_static"):  # no header: logged when received
            received_s = copy[topic].log_time_s
            assert np.all(np.diff(received_s) >= 0.0) and received_s[0] >= 0.0 and received_s[-1] <= 2.0
        for name, values in series.fields.items():
            np.testing.assert_array_equal(copy[topic][name], values, err_msg=f"{topic} {name}")
        assert all(_fields_equal(a, b) for a, b in zip(copy[topic].messages, series.messages, strict=True))
    compact = copy["/uav2/state_compact"]
    assert compact.msgtype == "nsb_transport_msgs/msg/VehicleState"
    np.testing.assert_array_equal(
        compact.log_time_s, series_log := original["/uav2/state_compact"].log_time_s
    )
    assert len(series_log) == 1001  # 2 s of 2 ms periods, and the state the run ends in


def test_replay_loop_with_domain_id_option(tmp_path, processes):
    from nsb_transport.bag.writer import RunBagWriter

    with RunBagWriter(tmp_path / "bag", 1) as writer:
        for k in range(20):
            writer.write_clock(0.01 * k)
            writer.write_cmd_vel(0.01 * k, 1, [k, 0.0, 0.0, 0.0])
    env = _ros_env(4)
    domain = env.pop("ROS_DOMAIN_ID")
    spec = tmp_path / "topics.json"
    spec.write_text(
        json.dumps({"/clock": "rosgraph_msgs/msg/Clock", "/uav1/cmd_vel": "geometry_msgs/msg/TwistStamped"})
    )
    received_file = tmp_path / "received.json"
    subscriber = _start(
        processes,
        ["-c", SUBSCRIBER, str(spec), "120", str(received_file), "40"],
        {**env, "ROS_DOMAIN_ID": domain},
    )
    replay = _start(
        processes,
        ["-m", "nsb_transport.cli", "replay", str(tmp_path), "--loop", "--rate", "4", "--domain-id", domain]
        + ["--wait-subscribers", "20"],
        env,
        stdout=subprocess.DEVNULL,
    )
    assert subscriber.wait(timeout=PROCESS_TIMEOUT_S) == 0
    replay.send_signal(signal.SIGINT)
    assert replay.wait(timeout=PROCESS_TIMEOUT_S) == 130
    rows = json.loads(received_file.read_text())
    store = default_typestore()
    commands = [
        store.deserialize_cdr(bytes.fromhex(data), "geometry_msgs/msg/TwistStamped").twist.linear.x
        for topic, _, data in rows
        if topic == "/uav1/cmd_vel"
    ]
    assert commands[:60] == [float(k % 20) for k in range(60)]  # three passes, each in order


def test_recorder_node_as_library_class_with_topic_regex(tmp_path):
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import String

    from nsb_ros.recorder import RecorderNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(_ros_env(5)["ROS_DOMAIN_ID"]))
    try:
        recorder = RecorderNode(context=context, bag_dir=str(tmp_path / "bag"), topic_regex="/uav1/.*")
        source = rclpy.create_node("source", context=context)
        wanted = source.create_publisher(TwistStamped, "/uav1/cmd_vel", 100)
        other = source.create_publisher(String, "/other", 100)
        executor = EventsExecutor(context=context)
        executor.add_node(recorder)
        for _ in range(200):  # discovery, at most ~10 s
            if wanted.get_subscription_count():
                break
            executor.spin_once(timeout_sec=0.05)
        for k in range(50):
            message = TwistStamped()
            message.header.stamp.sec = k
            message.twist.linear.z = 0.25 * k
            wanted.publish(message)
            other.publish(String(data="not recorded"))
        for _ in range(200):
            if recorder.counts.get("/uav1/cmd_vel") == 50:
                break
            executor.spin_once(timeout_sec=0.05)
        summary = recorder.close()
        executor.shutdown()
        recorder.destroy_node()
        source.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert summary["counts"] == {"/uav1/cmd_vel": 50}
    assert json.loads(counts_path(tmp_path / "bag").read_text())["counts"] == {"/uav1/cmd_vel": 50}
    series = read_run(tmp_path / "bag")["/uav1/cmd_vel"]
    np.testing.assert_allclose(series.log_time_s, np.arange(50.0), rtol=0, atol=1e-12)  # header stamps
    np.testing.assert_array_equal(series["linear_m_s"][:, 2], 0.25 * np.arange(50))
