"""Transforms and a scene that survives seeking (issue 11, items 1 and 2), in a bag of the embedded
runner (`run`) and one of the node graph (`launch`, real processes and DDS), each read back with
the independent `mcap` reader and its ROS 2 decoder:

- /tf and /tf_static place every LiDAR cloud: each point, taken from its cloud's frame through
  the tf tree at the cloud's own stamp to world, lies within 1 cm of a surface the LiDAR can see
  (an obstacle, the ground, another vehicle's sphere, the payload's cube; the world's geometry
  queries of ``nsb_transport.world``), and each kind of surface is hit;
- every frame a message names resolves to world through the tree;
- /scene (path, obstacles, the vehicles' bodies) and /tf_static are in every window of
  1 / record.scene_hz of the bag, transient local in the graph, so a seek anywhere shows them.
"""

import io
import os
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from nsb_transport.bag.markers import CYLINDER
from nsb_transport.runner import run_scenario
from nsb_transport.scenario import load_scenario
from nsb_transport.world import world_kernel

DURATION_S = 4.0
SCENE_HZ = 1.0  # /scene and /tf_static every second here (default 0.5 Hz)
TOLERANCE_M = 0.01
# Two vehicles hovering between a building and a tower, the ground seen (include_ground), the
# beams reaching 75 deg down to the payload: every kind of surface the LiDAR returns from is in
# view. Vehicles turned 30 deg, so the gimbal's yaw is not the identity.
SCENARIO = {
    "name": "tf_probe",
    "duration": DURATION_S,
    "vehicles": {"count": 2, "yaw": 30},
    "formation": {"side": 4.0},
    "path": {"type": "hover", "point": [0.0, 0.0, 10.0], "heading": 30},
    "obstacles": [
        {"box": {"center": [12.0, 3.0, 8.0], "size": [4.0, 6.0, 16.0]}},
        {"cylinder": {"center": [-10.0, 5.0], "radius": 2.0, "height": 30.0}},
    ],
    "lidar": {"include_ground": True, "vertical_fov_deg": [-75.0, 30.0]},
    "record": {"scene_hz": SCENE_HZ},
}


def _read(bag_dir: Path) -> dict[str, list[tuple[int, object, object]]]:
    """topic -> [(log time [ns], decoded message, channel)] with the `mcap` reader."""
    (mcap_file,) = bag_dir.glob("*.mcap")
    topics: dict[str, list] = {}
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            topics.setdefault(channel.topic, []).append((message.log_time, decoded, channel))
    return topics


def _stamp(header: object) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def _first_stamp(message: object) -> int:
    """The stamp [ns] of a TFMessage's first transform or a MarkerArray's first marker."""
    first = message.transforms[0] if hasattr(message, "transforms") else message.markers[0]
    return _stamp(first.header)


def _matrix(transform: object) -> np.ndarray:
    """4 x 4 homogeneous matrix of a geometry_msgs/Transform (parent <- child)."""
    q, t = transform.rotation, transform.translation
    w, x, y, z = q.w, q.x, q.y, q.z
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = (t.x, t.y, t.z)
    return m


class TfTree:
    """The bag's transforms: the static ones, and the dynamic ones at exactly each stamp."""

    def __init__(self, topics: dict) -> None:
        self.static: dict[str, tuple[str, np.ndarray]] = {}
        for _, message, _ in topics["/tf_static"]:
            for t in message.transforms:
                self.static[t.child_frame_id] = (t.header.frame_id, _matrix(t.transform))
        self.dynamic: dict[int, dict[str, tuple[str, np.ndarray]]] = {}
        for _, message, _ in topics["/tf"]:
            for t in message.transforms:
                edges = self.dynamic.setdefault(_stamp(t.header), {})
                edges[t.child_frame_id] = (t.header.frame_id, _matrix(t.transform))

    def frames(self) -> set[str]:
        names = {"world", *self.static}
        for edges in self.dynamic.values():
            names |= set(edges)
        return names

    def to_world(self, frame: str, stamp_ns: int) -> np.ndarray:
        """world <- frame at ``stamp_ns``; KeyError if a dynamic link has no transform stamped so."""
        matrix = np.eye(4)
        while frame != "world":
            parent, link = self.static[frame] if frame in self.static else self.dynamic[stamp_ns][frame]
            matrix = link @ matrix
            frame = parent
        return matrix


def _cloud_points(cloud: object) -> np.ndarray:
    fields = {f.name: f for f in cloud.fields}
    assert [(fields[a].offset, fields[a].datatype) for a in "xyz"] == [(0, 7), (4, 7), (8, 7)]
    rows = np.frombuffer(bytes(cloud.data), dtype=np.uint8).reshape(cloud.width, cloud.point_step)
    return np.column_stack([rows[:, 4 * k : 4 * k + 4].copy().view("<f4")[:, 0] for k in range(3)]).astype(
        float
    )


def _surface_distances(points: np.ndarray, scenario, tree: TfTree, stamp: int, own: int) -> dict:
    """|distance| (k,) of each world point to each kind of surface the LiDAR returns from."""
    world = scenario.world
    out = {"obstacle": np.abs(world.clearance(points)), "ground": np.abs(world.height_above_ground(points))}
    radius = scenario.lidar.vehicle_radius_m
    others = [
        tree.to_world(f"uav{i}/base_link", stamp)[:3, 3]
        for i in range(1, scenario.n_vehicles + 1)
        if i != own
    ]
    out["vehicle"] = np.min([np.abs(np.linalg.norm(points - c, axis=1) - radius) for c in others], axis=0)
    centre, half = tree.to_world("payload", stamp)[:3, 3], 0.5 * scenario.cables.payload.edge_m
    box = np.concatenate((centre - half, centre + half))
    out["payload"] = np.abs([world_kernel.box_signed_distance.py_func(*p, box) for p in points])
    return out


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("tf_scenario") / "tf_probe.yaml"
    path.write_text(yaml.safe_dump(SCENARIO))
    return path


@pytest.fixture(scope="module")
def embedded_run(scenario_file, tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("tf_embedded") / "run"
    result = run_scenario(load_scenario(scenario_file), run_dir, plot=False, progress_stream=io.StringIO())
    assert result.error is None
    return run_dir


@pytest.fixture(scope="module")
def embedded(embedded_run) -> dict:
    return _read(embedded_run / "bag")


@pytest.fixture(scope="module")
def graph(scenario_file, tmp_path_factory) -> dict:
    pytest.importorskip("rclpy")
    pytest.importorskip("tf2_msgs.msg")
    from nsb_ros import launch

    run_dir = tmp_path_factory.mktemp("tf_graph") / "run"
    run_dir.mkdir()
    graph = launch.start_graph(scenario_file, run_dir, compose_adaptation=True)
    try:
        assert launch.supervise(graph, drain_s=0.5) == 0
    finally:
        codes = graph.stop()
        graph.close()
    assert all(code == 0 for code in codes.values()), codes
    return _read(run_dir / "bag")


@pytest.fixture(params=["embedded", "graph"])
def bag(request) -> dict:
    return request.getfixturevalue(request.param)


def test_every_cloud_point_lies_on_a_surface_through_the_tf_tree(bag, scenario_file):
    scenario = load_scenario(scenario_file)
    tree = TfTree(bag)
    hits = dict.fromkeys(("obstacle", "ground", "vehicle", "payload"), 0)
    clouds = 0
    for i in range(1, scenario.n_vehicles + 1):
        for _, cloud, _ in bag[f"/uav{i}/lidar/points"]:
            assert cloud.header.frame_id == f"uav{i}/lidar"
            stamp = _stamp(cloud.header)
            local = _cloud_points(cloud)
            world = (
                tree.to_world(cloud.header.frame_id, stamp) @ np.column_stack((local, np.ones(len(local)))).T
            ).T
            distances = _surface_distances(world[:, :3], scenario, tree, stamp, own=i)
            nearest = np.min(list(distances.values()), axis=0)
            assert nearest.max() < TOLERANCE_M, (
                f"uav{i} cloud at {stamp} ns: a point {nearest.max():.3f} m off"
            )
            for kind, d in distances.items():
                hits[kind] += int(np.sum(d < TOLERANCE_M))
            clouds += 1
    assert clouds >= 2 * round(DURATION_S * scenario.record.scans_hz)
    assert all(count > 0 for count in hits.values()), hits


def test_a_wrong_transform_would_move_the_points_off_the_surfaces(embedded, scenario_file):
    """The check above can fail: the same clouds placed without the gimbal's turn (the body's
    roll and pitch left in) or with the LiDAR at the cable joint miss the surfaces."""
    scenario = load_scenario(scenario_file)
    tree = TfTree(embedded)
    _, cloud, _ = embedded["/uav1/lidar/points"][-1]
    stamp = _stamp(cloud.header)
    local = np.column_stack((_cloud_points(cloud), np.ones(cloud.width)))
    at_joint = tree.to_world("uav1/lidar", stamp)
    at_joint[:3, 3] = tree.to_world("uav1/cable_joint", stamp)[:3, 3]
    wrong = {"no gimbal": tree.to_world("uav1/base_link", stamp), "at the joint": at_joint}
    for name, matrix in wrong.items():
        world = (matrix @ local.T).T[:, :3]
        nearest = np.min(list(_surface_distances(world, scenario, tree, stamp, own=1).values()), axis=0)
        assert nearest.max() > TOLERANCE_M, name


def test_every_frame_a_message_names_resolves_to_world(bag):
    tree = TfTree(bag)
    frames = tree.frames()
    for topic, messages in bag.items():
        for _, message, _ in messages:
            named = []
            if hasattr(message, "markers"):
                named = [m.header.frame_id for m in message.markers]
            elif hasattr(message, "header"):
                named = [message.header.frame_id]
                named += [message.child_frame_id] if hasattr(message, "child_frame_id") else []
            assert set(named) <= frames, (topic, set(named) - frames)
    stamp = _stamp(bag["/uav1/lidar/points"][0][1].header)
    for frame in frames:
        tree.to_world(frame, stamp)  # a chain to world, no missing link


def test_the_scene_is_in_every_window_of_the_bag(bag, scenario_file):
    scenario = load_scenario(scenario_file)
    period_ns = round(1e9 / scenario.record.scene_hz)
    for topic in ("/scene", "/tf_static"):
        stamps = np.array([_first_stamp(m) for _, m, _ in bag[topic]])
        log_times = np.array([t for t, _, _ in bag[topic]])
        assert stamps[0] == 0
        # The first marker sample at or after each multiple of the period (within a 2 ms period).
        assert len(stamps) == int(DURATION_S * SCENE_HZ + 1e-9) + 1, topic
        assert np.all(np.diff(stamps) <= period_ns + 2_000_000), topic
        # Where a seek lands: the graph's recorder logs them on its /clock (50 Hz) as received.
        assert np.all(np.abs(log_times - stamps) <= 20_000_000), topic
    _, scene, channel = bag["/scene"][-1]
    assert b"transient_local" in channel.metadata["offered_qos_profiles"].encode()
    by_ns = {}
    for marker in scene.markers:
        by_ns.setdefault(marker.ns, []).append(marker)
    assert {"path", "boxes", "cylinders", "uav1/body", "uav2/body"} <= set(by_ns)
    assert len(by_ns["path"][0].points) > 100
    # The X-Cell's main-rotor disc (radius 0.775 m), frame-locked to its base_link.
    rotor = by_ns["uav1/body"][0]
    assert rotor.type == CYLINDER and rotor.frame_locked and rotor.header.frame_id == "uav1/base_link"
    assert rotor.scale.x == pytest.approx(2 * scenario.heli.main_rotor_radius_m)
    # /markers holds only what moves: the cables and the payload.
    _, markers, _ = bag["/markers"][-1]
    assert {m.ns for m in markers.markers} == {"cables", "payload"}


def _transforms(message: object) -> list[tuple]:
    return [
        (t.header.frame_id, t.child_frame_id, _stamp(t.header), tuple(_matrix(t.transform).ravel()))
        for t in message.transforms
    ]


def test_the_graph_sends_the_embedded_runners_transforms(embedded, graph):
    """/tf and /tf_static of both bags at the same stamps with equal transforms (lockstep: the
    same numbers)."""
    for topic in ("/tf", "/tf_static"):
        ours = {_first_stamp(m): _transforms(m) for _, m, _ in embedded[topic]}
        theirs = {_first_stamp(m): _transforms(m) for _, m, _ in graph[topic]}
        assert ours == theirs, topic
    assert len(ours) == int(DURATION_S * SCENE_HZ + 1e-9) + 1


def test_each_vehicle_kind_draws_its_own_body():
    """The body marker is chosen per kind: the X-Cell's main and tail rotor discs, the
    quadrotor's four discs at its hubs; an unknown kind is refused by name."""
    from nsb_transport.bag.markers import BODY_SHAPES, body_markers
    from nsb_transport.vehicles.quadrotor.params import QuadrotorParams
    from nsb_transport.vehicles.xcell60.params import XCellParams

    xcell = body_markers(3, "xcell60", XCellParams(), (1, 0))
    quad_params = QuadrotorParams()
    quad = body_markers(3, "quadrotor", quad_params, (1, 0))
    for markers in (xcell, quad):
        assert all(m.header.frame_id == "uav3/base_link" and m.frame_locked for m in markers)
        assert len({(m.ns, m.id) for m in markers}) == len(markers)
    assert [m.scale.x for m in xcell if m.type == CYLINDER] == pytest.approx([1.55, 0.26])
    hubs = sorted((m.pose.position.x, m.pose.position.y) for m in quad if m.type == CYLINDER)
    ax, ay = quad_params.rotor_arm_x_m, quad_params.rotor_arm_y_m
    assert hubs == pytest.approx(sorted([(ax, ay), (-ax, -ay), (ax, -ay), (-ax, ay)]))
    assert set(BODY_SHAPES) == {"xcell60", "quadrotor"}
    with pytest.raises(ValueError, match="'glider'"):
        body_markers(1, "glider", None, (0, 0))


def test_replay_latches_the_static_transforms_and_the_scene(embedded_run):
    """``replay`` publishes /tf_static and /scene transient local (the bag says their publishers
    offered that), so a viewer that subscribes after the replay sent them still gets the last."""
    rclpy = pytest.importorskip("rclpy")
    pytest.importorskip("tf2_msgs.msg")
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from nsb_ros.recorder import message_class
    from nsb_ros.replay import latched_topics, play

    bag_dir = embedded_run / "bag"
    assert latched_topics(bag_dir) == {"/tf_static", "/scene"}
    topics = {"/tf_static": "tf2_msgs/msg/TFMessage", "/scene": "visualization_msgs/msg/MarkerArray"}
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=150 + os.getpid() % 50)
    try:
        publisher = rclpy.create_node("replay_probe", context=context)
        playback = play(publisher, bag_dir, topics, rate=50.0)
        assert playback.counts == {t: int(DURATION_S * SCENE_HZ + 1e-9) + 1 for t in topics}
        late = rclpy.create_node("late_viewer", context=context)
        qos = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        received: dict[str, list] = {t: [] for t in topics}
        for topic, typename in topics.items():
            late.create_subscription(message_class(typename), topic, received[topic].append, qos)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(late)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not all(received.values()):
            executor.spin_once(timeout_sec=0.1)
    finally:
        rclpy.shutdown(context=context)
    last_ns = round(int(DURATION_S * SCENE_HZ + 1e-9) / SCENE_HZ * 1e9)
    for topic, messages in received.items():
        assert len(messages) == 1, topic  # the last one only: keep-last 1, as tf2 latches
        first = messages[0].transforms[0] if topic == "/tf_static" else messages[0].markers[0]
        assert first.header.stamp.sec * 1_000_000_000 + first.header.stamp.nanosec == last_ns, topic
