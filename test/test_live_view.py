"""The live view (nsb_transport.live): a real WebSocket client speaking the Foxglove protocol
(subprotocol foxglove.sdk.v1: the ws-protocol's foxglove.websocket.v1 as foxglove-sdk 0.30 names
it; serverInfo and advertise JSON frames, subscribe, binary message-data frames) against
``nsb-transport run --live``, ``replay --live`` and ``launch --live``; the CDR payloads are
decoded with rosbags and compared with the bag the same run wrote."""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import time
from collections import namedtuple
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from nsb_transport.bag.types import default_typestore
from nsb_transport.live import LiveView
from nsb_transport.scenario import load_scenario

SUBPROTOCOL = "foxglove.sdk.v1"  # foxglove-sdk 0.30 (the ws-protocol's foxglove.websocket.v1 renamed)
MESSAGE_DATA = 0x01  # binary opcode of a message (subscription id u32, log time u64, payload)
TOPIC = "/uav1/state"
PAYLOAD_TOPIC = "/payload/state"
RUN_S = 3.0
PATH_SPEED_M_S = 2.0  # nu_max of the scenario's path
SCENARIO = f"""
name: live_line
duration: {RUN_S}
vehicles:
  count: 3
formation:
  side: 4.0
rho: even
path:
  type: line
  start: [0.0, 0.0, 10.0]
  end: [40.0, 0.0, 12.0]
  nu_max: {PATH_SPEED_M_S}
record:
  states_hz: 50
  viewer_hz: 20
  scans_hz: 5
  markers_hz: 2
"""
Record = namedtuple("Record", "topic typename")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _connect(port: int, process: subprocess.Popen | None, timeout_s: float = 240.0) -> ClientConnection:
    """A Foxglove client on 127.0.0.1:port, once the server is up (compilation comes first)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], open_timeout=5)
        except OSError:
            if process is not None and process.poll() is not None:
                raise AssertionError(f"the server's process exited with {process.returncode}") from None
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _advertised(ws: ClientConnection, topics: set[str], timeout_s: float = 30.0) -> dict[str, dict]:
    """topic -> advertised channel, once every one of ``topics`` is advertised."""
    channels: dict[str, dict] = {}
    deadline = time.monotonic() + timeout_s
    while not topics <= channels.keys():
        frame = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
        if isinstance(frame, str):
            message = json.loads(frame)
            if message["op"] == "advertise":
                channels |= {c["topic"]: c for c in message["channels"]}
    return channels


def _subscribe(ws: ClientConnection, channels: dict[str, dict], topics: list[str]) -> dict[int, str]:
    """Subscribe ``topics``; subscription id -> topic."""
    subscriptions = {k + 1: topic for k, topic in enumerate(topics)}
    ws.send(
        json.dumps(
            {
                "op": "subscribe",
                "subscriptions": [
                    {"id": k, "channelId": channels[t]["id"]} for k, t in subscriptions.items()
                ],
            }
        )
    )
    return subscriptions


def _messages(
    ws: ClientConnection, subscriptions: dict[int, str], timeout_s: float, channels: dict | None = None
) -> dict[str, list]:
    """topic -> [(log time [ns], CDR bytes)] until the server closes or ``timeout_s`` passes;
    channels advertised meanwhile are added to ``channels``."""
    received: dict[str, list] = {topic: [] for topic in subscriptions.values()}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            frame = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
        except (ConnectionClosed, TimeoutError):
            break
        if isinstance(frame, str) and channels is not None:
            message = json.loads(frame)
            if message["op"] == "advertise":
                channels |= {c["topic"]: c for c in message["channels"]}
        elif isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
            subscription, log_time_ns = struct.unpack_from("<IQ", frame, 1)
            received[subscriptions[subscription]].append((log_time_ns, frame[13:]))
    return received


def _bag_messages(bag_dir: Path, topic: str) -> list[tuple[int, bytes]]:
    (mcap_file,) = bag_dir.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        return [(m.log_time, m.data) for _, _, m in make_reader(stream).iter_messages(topics=[topic])]


def _assert_physical(messages: list[tuple[int, bytes]], start_m: np.ndarray, speed_m_s: float) -> None:
    """Odometry messages whose positions start at ``start_m`` and move no faster than a vehicle
    can, stamped with the times they were sent under, increasing."""
    store = default_typestore()
    decoded = [store.deserialize_cdr(data, "nav_msgs/msg/Odometry") for _, data in messages]
    times_s = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in decoded])
    log_times_s = np.array([t for t, _ in messages]) * 1e-9
    positions = np.array(
        [[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in decoded]
    )
    assert np.all(np.diff(times_s) > 0.0)
    np.testing.assert_allclose(times_s, log_times_s, atol=1e-9)
    assert times_s[0] == 0.0
    assert np.linalg.norm(positions[0] - start_m) < 0.05
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1) / np.diff(times_s)
    assert steps.max() < speed_m_s


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """``nsb-transport run --live`` with a client subscribed from the start: what the client
    received on /uav1/state and /payload/state, the advertised channels, the run directory."""
    tmp = tmp_path_factory.mktemp("h-live-run")
    scenario = tmp / "live.yaml"
    scenario.write_text(SCENARIO)
    port = _free_port()
    run_dir = tmp / "run"
    command = [
        sys.executable, "-m", "nsb_transport.cli", "run", str(scenario), "--out", str(run_dir),
        "--quiet", "--no-plot", "--live", "--live-port", str(port), "--live-wait", "120",
    ]  # fmt: skip
    process = subprocess.Popen(command, env=dict(os.environ), stdout=subprocess.DEVNULL)
    try:
        with _connect(port, process) as ws:
            channels = _advertised(ws, {TOPIC})
            subscriptions = _subscribe(ws, channels, [TOPIC])
            received = _messages(ws, subscriptions, timeout_s=240.0, channels=channels)
        assert process.wait(timeout=120) in (0, 1)  # 1: the short run fails path_completed
    finally:
        process.kill()
        process.wait()
    return load_scenario(scenario), channels, received, run_dir


def test_run_live_streams_the_bags_messages(live_run):
    scenario, channels, received, run_dir = live_run
    channel = channels[TOPIC]
    assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg")
    assert channel["schemaName"] == "nav_msgs/msg/Odometry"
    assert "geometry_msgs/PoseWithCovariance pose" in channel["schema"]
    # Every topic of the bag is advertised.
    with (next((run_dir / "bag").glob("*.mcap"))).open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert {c.topic for c in summary.channels.values()} <= channels.keys()
    # Subscribed before the run (--live-wait): every message of the bag, the same bytes.
    assert received[TOPIC] == _bag_messages(run_dir / "bag", TOPIC)
    assert len(received[TOPIC]) == round(RUN_S * scenario.record.viewer_hz) + 1
    _assert_physical(received[TOPIC], scenario.vehicle_pos_enu[0], speed_m_s=2.0 * PATH_SPEED_M_S)


def test_replay_live_serves_an_old_run_paced(live_run, tmp_path):
    """``replay --live`` of the run above at --rate 2: the same messages, spread over the run's
    span divided by the rate."""
    scenario, _, _, run_dir = live_run
    rate = 2.0
    port = _free_port()
    command = [
        sys.executable, "-m", "nsb_transport.cli", "replay", str(run_dir), "--live", "--live-port", str(port),
        "--rate", str(rate), "--wait-subscribers", "60", "--topics", TOPIC, PAYLOAD_TOPIC,
    ]  # fmt: skip
    process = subprocess.Popen(command, env=dict(os.environ), stdout=subprocess.DEVNULL)
    try:
        with _connect(port, process, timeout_s=60.0) as ws:
            channels = _advertised(ws, {TOPIC, PAYLOAD_TOPIC})
            subscriptions = _subscribe(ws, channels, [TOPIC, PAYLOAD_TOPIC])
            t0 = time.monotonic()
            received = _messages(ws, subscriptions, timeout_s=60.0)
            wall_s = time.monotonic() - t0
        assert process.wait(timeout=30) == 0
    finally:
        process.kill()
        process.wait()
    for topic in (TOPIC, PAYLOAD_TOPIC):
        assert received[topic] == _bag_messages(run_dir / "bag", topic)
    _assert_physical(received[TOPIC], scenario.vehicle_pos_enu[0], speed_m_s=2.0 * PATH_SPEED_M_S)
    print(f"replay --live at rate {rate:g}: {wall_s:.2f} s from the subscription to the end")
    assert RUN_S / rate - 0.1 < wall_s < RUN_S / rate + 5.0


def test_a_late_client_gets_the_latched_topics_last_message():
    """/tf_static and /scene are sent once or seldom in a run: a client subscribing after
    them still gets their last message."""
    store = default_typestore()
    tf = store.types["tf2_msgs/msg/TFMessage"]
    transform = store.types["geometry_msgs/msg/TransformStamped"]
    header = store.types["std_msgs/msg/Header"]
    stamp = store.types["builtin_interfaces/msg/Time"]
    tr = store.types["geometry_msgs/msg/Transform"]
    vec = store.types["geometry_msgs/msg/Vector3"]
    quat = store.types["geometry_msgs/msg/Quaternion"]
    message = tf(
        [
            transform(
                header(stamp(0, 0), "uav1/base_link"), "uav1/lidar", tr(vec(0.0, 0.0, -0.3), quat(0, 0, 0, 1))
            )
        ]
    )
    data = store.serialize_cdr(message, "tf2_msgs/msg/TFMessage")
    scene_data = store.serialize_cdr(
        store.types["visualization_msgs/msg/MarkerArray"]([]), "visualization_msgs/msg/MarkerArray"
    )
    with LiveView(store, 0) as live:
        live.write_many([Record("/tf_static", "tf2_msgs/msg/TFMessage")], [0], [data])
        live.write_many([Record("/scene", "visualization_msgs/msg/MarkerArray")], [1], [scene_data])
        live.write_many([Record("/clock", "rosgraph_msgs/msg/Clock")], [5], [store.serialize_cdr(
            store.types["rosgraph_msgs/msg/Clock"](stamp(0, 5)), "rosgraph_msgs/msg/Clock")])  # fmt: skip
        with _connect(live.port, None, timeout_s=10.0) as ws:
            channels = _advertised(ws, {"/tf_static", "/scene", "/clock"})
            subscriptions = _subscribe(ws, channels, ["/tf_static", "/scene", "/clock"])
            received = _messages(ws, subscriptions, timeout_s=2.0)
    assert received["/tf_static"] == [(0, data)]
    assert received["/scene"] == [(1, scene_data)]
    assert received["/clock"] == []  # not latched: only what comes after the subscription
    decoded = store.deserialize_cdr(received["/tf_static"][0][1], "tf2_msgs/msg/TFMessage")
    assert decoded.transforms[0].child_frame_id == "uav1/lidar"


def test_launch_live_streams_the_graphs_bag(tmp_path):
    """``nsb-transport launch --live``: the recorder in the simulator's process (the default;
    test_launch_table checks that ``live_port`` reaches a separate one) serves what it
    records; the client subscribes as the topics are advertised, before the simulator starts
    (it waits for the recorder), and gets the bag's messages."""
    pytest.importorskip("rclpy")
    pytest.importorskip("nsb_transport_msgs.msg")
    duration_s = 1.0
    scenario = tmp_path / "live.yaml"
    scenario.write_text(SCENARIO)
    port = _free_port()
    run_dir = tmp_path / "graph"
    command = [
        sys.executable, "-m", "nsb_transport.cli", "launch", str(scenario), "--out", str(run_dir),
        "--duration", str(duration_s), "--compose-adaptation", "--no-plot",
        "--live", "--live-port", str(port),
    ]  # fmt: skip
    process = subprocess.Popen(command, env=dict(os.environ), stdout=subprocess.DEVNULL)
    try:
        with _connect(port, process, timeout_s=240.0) as ws:
            channels = _advertised(ws, {TOPIC}, timeout_s=240.0)
            subscriptions = _subscribe(ws, channels, [TOPIC])
            received = _messages(ws, subscriptions, timeout_s=240.0)
        assert process.wait(timeout=120) in (0, 1)  # 1: the short run fails path_completed
    finally:
        process.kill()
        process.wait()
    assert (channels[TOPIC]["encoding"], channels[TOPIC]["schemaEncoding"]) == ("cdr", "ros2msg")
    assert received[TOPIC] == _bag_messages(run_dir / "bag", TOPIC)
    assert len(received[TOPIC]) == round(duration_s * load_scenario(scenario).record.viewer_hz) + 1
    _assert_physical(
        received[TOPIC], load_scenario(scenario).vehicle_pos_enu[0], speed_m_s=2.0 * PATH_SPEED_M_S
    )


def test_a_busy_port_is_refused_before_anything_is_written(tmp_path):
    scenario = tmp_path / "live.yaml"
    scenario.write_text(SCENARIO)
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        command = [
            sys.executable, "-m", "nsb_transport.cli", "run", str(scenario), "--out", str(tmp_path / "run"),
            "--quiet", "--live", "--live-port", str(port),
        ]  # fmt: skip
        result = subprocess.run(command, env=dict(os.environ), capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert not (tmp_path / "run").exists()
    assert len(result.stderr.strip().splitlines()) == 1  # one line naming the port
