"""Recording layer: a synthetic run written with RunBagWriter and read back by the independent
``mcap`` + ``mcap_ros2`` reader and by ``read_run``; message definitions; error cases."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

from nsb_transport.bag import (
    BagExistsError,
    BagNotFoundError,
    CorruptBagError,
    MsgDefinitionError,
    OldBagLayoutError,
    RunBagWriter,
    TopicNotFoundError,
    decode_scan,
    default_typestore,
    find_msg_dir,
    make_typestore,
    read_run,
)
from nsb_transport.bag.clouds import CLOUD_DTYPE, CLOUD_FIELDS
from nsb_transport.bag.types import (
    ACTUATOR_COMMAND,
    FIXED_FIELDS,
    OWN_TYPES,
    FixedLayout,
    default_message,
    fixed_fields,
    fixed_paths,
)
from nsb_transport.bag.writer import message_template

ROOT = Path(__file__).resolve().parents[1]
MSG_PKG = ROOT / "msg_defs" / "nsb_transport_msgs"
N_VEHICLES = 3
KINDS = ("xcell60", "quadrotor", "xcell60")  # a mixed fleet: 5 and 4 actuator commands
COMMAND_SIZES = (5, 4, 5)
RUN_ID = "bagtest7"
STEPS = 300
DT_S = 0.01
SLOW_EVERY = 10  # scans, markers and status every 10 steps
BOXES = np.array([[10.0, -5.0, 0.0, 20.0, 5.0, 30.0]])
CYLINDERS = np.array([[-30.0, 12.0, 4.0, 0.0, 40.0], [5.0, 40.0, 2.5, 10.0, 25.0]])
PATH = np.column_stack((np.cos(np.linspace(0, 6, 50)), np.sin(np.linspace(0, 6, 50)), np.full(50, 8.0)))
FIXED_TOPICS = {
    "state": "nav_msgs/msg/Odometry",
    "state_compact": "nsb_transport_msgs/msg/VehicleState",
    "cable_force": "geometry_msgs/msg/WrenchStamped",
    "cable_force_reading": "nsb_transport_msgs/msg/CableForce",
    "cmd_vel": "geometry_msgs/msg/TwistStamped",
    "servo_cmd": "nsb_transport_msgs/msg/ActuatorCommand",
}


def _unit_quat(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def _write_run(bag_dir: Path) -> dict:
    """Write the synthetic run; return what was written, by topic, for comparison."""
    rng = np.random.default_rng(7)
    sent: dict = defaultdict(list)
    with RunBagWriter(bag_dir, N_VEHICLES, kinds=KINDS, run_id=RUN_ID) as writer:
        for k in range(STEPS):
            t = k * DT_S
            writer.write_clock(t)
            sent["/clock"].append(t)
            for i in range(1, N_VEHICLES + 1):
                pos, vel, rates = rng.normal(size=(3, 3)) * [[50.0], [5.0], [1.0]]
                quat = _unit_quat(rng)
                writer.write_vehicle_state(t, i, pos, quat, vel, rates)
                rotor, a1, b1 = 160.0 + rng.normal(), 0.01 * rng.normal(), 0.01 * rng.normal()
                writer.write_compact_state(t, i, pos, vel, quat, rates, rotor, a1, b1)
                sent[f"/uav{i}/state"].append((t, pos, quat, vel, rates))
                sent[f"/uav{i}/state_compact"].append((t, pos, vel, quat, rates, rotor, a1, b1))
                force = rng.normal(size=3) * 10.0
                filtered = np.linalg.norm(force) + rng.normal()
                writer.write_cable_force(t, i, force, np.linalg.norm(force), filtered)
                sent[f"/uav{i}/cable_force_reading"].append((t, force, np.linalg.norm(force), filtered))
                vc = rng.normal(size=4)
                writer.write_cmd_vel(t, i, vc)
                sent[f"/uav{i}/cmd_vel"].append((t, vc))
                cmd = rng.normal(size=COMMAND_SIZES[i - 1]) * 0.1
                writer.write_actuator_cmd(t, i, cmd)
                sent[f"/uav{i}/servo_cmd"].append((t, cmd))
            payload_pos, payload_vel = rng.normal(size=(2, 3))
            writer.write_payload_state(t, payload_pos, payload_vel)
            sent["/payload/state"].append((t, payload_pos, payload_vel))
            if k % SLOW_EVERY == 0:
                for i in range(1, N_VEHICLES + 1):
                    hits = int(rng.integers(0, 40))  # an empty scan included (k = 0 possible)
                    points = rng.normal(size=(hits, 3)) * 20.0
                    rng_m, az, el = (
                        np.linalg.norm(points, axis=1),
                        rng.normal(size=hits),
                        rng.normal(size=hits),
                    )
                    writer.write_scan(t, i, points, rng_m, az, el)
                    sent[f"/uav{i}/lidar/points"].append((t, points, rng_m, az, el))
                cables = rng.normal(size=(N_VEHICLES, 12, 3))
                static = k % (3 * SLOW_EVERY) == 0  # path and obstacles every third message
                writer.write_markers(
                    t,
                    cables,
                    payload_pos,
                    0.4,
                    PATH if static else None,
                    BOXES if static else None,
                    CYLINDERS if static else None,
                )
                sent["/markers"].append((t, cables, payload_pos, static))
                pairs = np.array([[1, 2], [2, 3]])[: k % 3]
                status = dict(
                    path_error_m=abs(rng.normal()),
                    formation_error_m=np.abs(rng.normal(size=N_VEHICLES)),
                    s_m=0.5 * k,
                    nu_m_s=2.0,
                    load_share=rng.dirichlet(np.ones(N_VEHICLES)),
                    load_share_target=np.full(N_VEHICLES, 1.0 / N_VEHICLES),
                    active_pairs=pairs,
                    min_distance_m=3.0 + rng.random(),
                    obstacle_active_vehicles=[2] if k % 20 else [],
                )
                writer.write_status(t, **status)
                sent["/controller/status"].append((t, status))
    return sent


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    bag_dir = tmp_path_factory.mktemp("bags") / "run"
    return bag_dir, _write_run(bag_dir)


def _decoded(bag_dir: Path) -> tuple[dict, dict]:
    """Decode every message with mcap + mcap_ros2: topic -> [(schema name, log time, msg)], and
    the file summary's per-topic message counts."""
    (mcap_file,) = bag_dir.glob("*.mcap")
    out: dict = defaultdict(list)
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            out[channel.topic].append((schema.name, message.log_time, decoded))
    counts = {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}
    return out, counts


@pytest.fixture(scope="module")
def decoded(run: tuple[Path, dict]) -> tuple[dict, dict]:
    return _decoded(run[0])


def _stamp_s(header: object) -> float:
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def _xyz(v: object) -> list[float]:
    return [v.x, v.y, v.z]


def _wxyz(q: object) -> list[float]:
    return [q.w, q.x, q.y, q.z]


# -- the independent reader ------------------------------------------------------------------


def test_every_topic_has_its_schema_and_count(run, decoded):
    _, sent = run
    messages, summary_counts = decoded
    expected_types = {"/clock": "rosgraph_msgs/msg/Clock", "/payload/state": "nav_msgs/msg/Odometry"}
    expected_types |= {"/markers": "visualization_msgs/msg/MarkerArray"}
    expected_types |= {"/controller/status": "nsb_transport_msgs/msg/ControllerStatus"}
    for i in range(1, N_VEHICLES + 1):
        expected_types |= {f"/uav{i}/{name}": typ for name, typ in FIXED_TOPICS.items()}
        expected_types[f"/uav{i}/lidar/points"] = "sensor_msgs/msg/PointCloud2"
    assert set(messages) == set(expected_types)
    for topic, typename in expected_types.items():
        assert {schema for schema, _, _ in messages[topic]} == {typename}, topic
        expected = STEPS if topic.endswith("/cable_force") else len(sent[topic])
        assert len(messages[topic]) == expected == summary_counts[topic], topic
    assert len(messages["/uav1/state"]) == STEPS
    assert len(messages["/markers"]) == STEPS // SLOW_EVERY


def test_stamps_increase_and_equal_log_time(decoded):
    messages, _ = decoded
    for topic, items in messages.items():
        log_s = np.array([log for _, log, _ in items]) * 1e-9
        stamps = np.array([_stamp_s_any(m) for _, _, m in items])
        assert np.all(np.diff(log_s) > 0), topic
        assert np.allclose(stamps, log_s, atol=1e-9), topic


def _stamp_s_any(message: object) -> float:
    """Header stamp; the clock value of a Clock; the first (cable) marker's stamp of a MarkerArray."""
    if hasattr(message, "clock"):
        return message.clock.sec + 1e-9 * message.clock.nanosec
    if hasattr(message, "markers"):
        return _stamp_s(message.markers[0].header)
    return _stamp_s(message.header)


def test_vehicle_states_decode_to_what_was_written(run, decoded):
    _, sent = run
    messages, _ = decoded
    for i in range(1, N_VEHICLES + 1):
        for (t, pos, quat, vel, rates), (_, _, odom) in zip(
            sent[f"/uav{i}/state"], messages[f"/uav{i}/state"], strict=True
        ):
            assert odom.header.frame_id == "world" and odom.child_frame_id == f"uav{i}/base_link"
            assert _stamp_s(odom.header) == pytest.approx(t, abs=1e-9)
            assert np.allclose(_xyz(odom.pose.pose.position), pos, rtol=0, atol=1e-12)
            assert np.allclose(_wxyz(odom.pose.pose.orientation), quat, atol=1e-15)
            # Odometry twist lives in the child (body) frame: v_body = R^T v_world.
            body = Rotation.from_quat(quat[[1, 2, 3, 0]]).inv().apply(vel)
            assert np.allclose(_xyz(odom.twist.twist.linear), body, atol=1e-12)
            assert np.allclose(_xyz(odom.twist.twist.angular), rates, atol=1e-15)
            assert np.count_nonzero(odom.pose.covariance) == 0
        for (_, pos, vel, quat, rates, rotor, a1, b1), (_, _, state) in zip(
            sent[f"/uav{i}/state_compact"], messages[f"/uav{i}/state_compact"], strict=True
        ):
            assert np.allclose(_xyz(state.position), pos, atol=1e-12)
            assert np.allclose(_xyz(state.velocity), vel, atol=1e-12)
            assert np.allclose(_wxyz(state.orientation), quat, atol=1e-15)
            assert np.allclose(_xyz(state.body_rates), rates, atol=1e-15)
            assert (state.rotor_speed_rad_s, state.flap_a1_rad, state.flap_b1_rad) == (rotor, a1, b1)
            assert (state.kind, state.run_id) == (KINDS[i - 1], RUN_ID)
    for (_, pos, vel), (_, _, odom) in zip(sent["/payload/state"], messages["/payload/state"], strict=True):
        assert odom.child_frame_id == "payload"
        assert np.allclose(_xyz(odom.pose.pose.position), pos, atol=1e-15)
        assert _wxyz(odom.pose.pose.orientation) == [1.0, 0.0, 0.0, 0.0]
        assert np.allclose(_xyz(odom.twist.twist.linear), vel, atol=1e-15)


def test_forces_and_commands_decode_to_what_was_written(run, decoded):
    _, sent = run
    messages, _ = decoded
    for i in range(1, N_VEHICLES + 1):
        readings = zip(
            sent[f"/uav{i}/cable_force_reading"], messages[f"/uav{i}/cable_force_reading"], strict=True
        )
        for k, ((_, force, norm, filtered), (_, _, reading)) in enumerate(readings):
            assert np.allclose(_xyz(reading.force_n), force, atol=1e-15)
            assert (reading.norm_n, reading.filtered_norm_n) == (norm, filtered)
            wrench = messages[f"/uav{i}/cable_force"][k][2]
            assert wrench.header.frame_id == "world"
            assert np.allclose(_xyz(wrench.wrench.force), force, atol=1e-15)
            assert _xyz(wrench.wrench.torque) == [0.0, 0.0, 0.0]
        for (_, vc), (_, _, twist) in zip(
            sent[f"/uav{i}/cmd_vel"], messages[f"/uav{i}/cmd_vel"], strict=True
        ):
            assert np.allclose([*_xyz(twist.twist.linear), twist.twist.angular.z], vc, atol=1e-15)
            assert (twist.twist.angular.x, twist.twist.angular.y) == (0.0, 0.0)
        for (_, cmd), (_, _, servo) in zip(
            sent[f"/uav{i}/servo_cmd"], messages[f"/uav{i}/servo_cmd"], strict=True
        ):
            assert len(servo.command) == COMMAND_SIZES[i - 1] and np.array_equal(servo.command, cmd)
            assert (servo.kind, servo.run_id) == (KINDS[i - 1], RUN_ID)
            assert servo.header.frame_id == f"uav{i}/base_link"


def test_scans_markers_and_status_decode_to_what_was_written(run, decoded):
    _, sent = run
    messages, _ = decoded
    for i in range(1, N_VEHICLES + 1):
        for (_, points, rng_m, az, el), (_, _, cloud) in zip(
            sent[f"/uav{i}/lidar/points"], messages[f"/uav{i}/lidar/points"], strict=True
        ):
            assert cloud.header.frame_id == f"uav{i}/lidar"
            assert [(f.name, f.offset, f.datatype) for f in cloud.fields] == [
                ("x", 0, 7), ("y", 4, 7), ("z", 8, 7),
                ("range", 16, 8), ("azimuth", 24, 8), ("elevation", 32, 8),
            ]  # fmt: skip
            assert cloud.width == len(points) and cloud.height == 1 and cloud.point_step == 40
            table = np.frombuffer(bytes(cloud.data), dtype=CLOUD_DTYPE)
            xyz = np.column_stack([table[a] for a in "xyz"])
            assert np.array_equal(xyz, np.asarray(points, dtype=np.float32))
            # The beams' range and angles exactly, as the controller gets them.
            for name, values in (("range", rng_m), ("azimuth", az), ("elevation", el)):
                assert np.array_equal(table[name], values)
    for (_, cables, payload_pos, static), (_, _, array) in zip(
        sent["/markers"], messages["/markers"], strict=True
    ):
        by_ns = defaultdict(list)
        for marker in array.markers:
            by_ns[marker.ns].append(marker)
            assert marker.header.frame_id == "world"
        assert [m.id for m in by_ns["cables"]] == list(range(1, N_VEHICLES + 1))
        for marker, cable in zip(by_ns["cables"], cables, strict=True):
            assert marker.type == 4 and np.allclose([_xyz(p) for p in marker.points], cable, atol=1e-15)
        (payload,) = by_ns["payload"]
        assert payload.type == 1 and np.allclose(_xyz(payload.pose.position), payload_pos, atol=1e-15)
        assert _xyz(payload.scale) == [0.4, 0.4, 0.4]
        assert bool(by_ns["path"]) == static and len(by_ns["cylinders"]) == (2 if static else 0)
        if static:
            assert np.allclose([_xyz(p) for p in by_ns["path"][0].points], PATH, atol=1e-15)
            (box,) = by_ns["boxes"]
            assert (
                box.type == 1
                and _xyz(box.pose.position) == [15.0, 0.0, 15.0]
                and _xyz(box.scale) == [10.0, 10.0, 30.0]
            )
            cyl = by_ns["cylinders"][1]
            assert (
                cyl.type == 3
                and _xyz(cyl.pose.position) == [5.0, 40.0, 17.5]
                and _xyz(cyl.scale) == [5.0, 5.0, 15.0]
            )
    for (_, status), (_, _, msg) in zip(
        sent["/controller/status"], messages["/controller/status"], strict=True
    ):
        for name in ("path_error_m", "s_m", "nu_m_s", "min_distance_m"):
            assert getattr(msg, name) == status[name]
        for name in ("formation_error_m", "load_share", "load_share_target"):
            assert np.array_equal(np.asarray(getattr(msg, name)), status[name])
        assert list(msg.active_pairs) == status["active_pairs"].ravel().tolist()
        assert list(msg.obstacle_active_vehicles) == status["obstacle_active_vehicles"]
        assert msg.min_obstacle_distance_m == math.inf


def test_metadata_and_embedded_custom_schemas(run):
    bag_dir, sent = run
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts["/uav2/state"] == STEPS and counts["/controller/status"] == STEPS // SLOW_EVERY
    assert info["custom_data"] == {
        "nsb_transport.complete": "true",
        "nsb_transport.n_vehicles": str(N_VEHICLES),
        "nsb_transport.vehicle_kinds": ",".join(KINDS),
        "nsb_transport.run_id": RUN_ID,
    }
    (mcap_file,) = bag_dir.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        schemas = {s.name: s.data.decode() for s in make_reader(stream).get_summary().schemas.values()}
    recorded = [t for t in OWN_TYPES if not t.endswith("/LockstepTick")]  # the graph's own tick
    for typename in recorded:
        stem = typename.rsplit("/", 1)[1]
        own_fields = (MSG_PKG / "msg" / f"{stem}.msg").read_text()
        text = schemas[typename]
        # Every field line of the .msg file (comments stripped) is in the embedded definition.
        for line in own_fields.splitlines():
            code = line.split("#", 1)[0].strip()
            if code:
                assert code.replace(" = ", "=") in text, (typename, code)
        assert "MSG: std_msgs/Header" in text


# -- read_run ----------------------------------------------------------------------------------


def test_read_run_returns_the_written_arrays(run):
    bag_dir, sent = run
    bag = read_run(bag_dir)
    assert bag.complete and bag.n_vehicles == N_VEHICLES
    t = np.arange(STEPS) * DT_S
    assert np.allclose(bag["/clock"].stamp_s, t, atol=1e-9)
    for i in range(1, N_VEHICLES + 1):
        state = bag[f"/uav{i}/state"]
        assert np.allclose(state.stamp_s, t, atol=1e-9) and np.allclose(state.log_time_s, t, atol=1e-9)
        _, pos, quat, vel, rates = (np.array(c) for c in zip(*sent[f"/uav{i}/state"], strict=True))
        assert np.allclose(state["position_m"], pos, atol=1e-12)
        assert np.allclose(state["quat_wxyz"], quat, atol=1e-15)
        assert np.allclose(state["velocity_m_s"], vel, atol=1e-12)  # back in the world frame
        assert np.allclose(state["rates_rad_s"], rates, atol=1e-15)
        compact = bag[f"/uav{i}/state_compact"]
        _, pos, vel, quat, rates, rotor, a1, b1 = (
            np.array(c) for c in zip(*sent[f"/uav{i}/state_compact"], strict=True)
        )
        for name, value in (
            ("position_m", pos),
            ("velocity_m_s", vel),
            ("quat_wxyz", quat),
            ("rates_rad_s", rates),
            ("rotor_speed_rad_s", rotor),
            ("flap_a1_rad", a1),
            ("flap_b1_rad", b1),
        ):
            assert np.array_equal(compact[name], value), name
        _, force, norm, filtered = (
            np.array(c) for c in zip(*sent[f"/uav{i}/cable_force_reading"], strict=True)
        )
        assert np.array_equal(bag[f"/uav{i}/cable_force_reading"]["force_n"], force)
        assert np.array_equal(bag[f"/uav{i}/cable_force_reading"]["norm_n"], norm)
        assert np.array_equal(bag[f"/uav{i}/cable_force_reading"]["filtered_norm_n"], filtered)
        assert np.array_equal(bag[f"/uav{i}/cable_force"]["force_n"], force)
        _, vc = (np.array(c) for c in zip(*sent[f"/uav{i}/cmd_vel"], strict=True))
        assert np.array_equal(bag[f"/uav{i}/cmd_vel"]["v_c"], vc)
        _, cmd = (np.array(c) for c in zip(*sent[f"/uav{i}/servo_cmd"], strict=True))
        servo = bag[f"/uav{i}/servo_cmd"]
        assert servo["command"].shape == (STEPS, COMMAND_SIZES[i - 1])
        assert np.array_equal(servo["command"], cmd)
        for series in (servo, compact):
            assert set(series["kind"]) == {KINDS[i - 1]} and set(series["run_id"]) == {RUN_ID}
        scans = bag[f"/uav{i}/lidar/points"]
        for (_, points, rng_m, az, el), cloud in zip(
            sent[f"/uav{i}/lidar/points"], scans.messages, strict=True
        ):
            scan = decode_scan(cloud)
            assert scan.points_m.shape == points.shape
            assert np.allclose(scan.points_m, points, rtol=1e-6, atol=1e-5)
            assert np.allclose(scan.range_m, rng_m, rtol=1e-6)
            assert np.allclose(scan.azimuth_rad, az, rtol=1e-6, atol=1e-7)
            assert np.allclose(scan.elevation_rad, el, rtol=1e-6, atol=1e-7)
    status = bag["/controller/status"]
    assert status["formation_error_m"].shape == (STEPS // SLOW_EVERY, N_VEHICLES)
    assert np.allclose(status["load_share"].sum(axis=1), 1.0)
    assert np.array_equal(status["s_m"], 0.5 * SLOW_EVERY * np.arange(STEPS // SLOW_EVERY))
    assert len(bag["/markers"].messages) == STEPS // SLOW_EVERY


def test_read_run_per_message_fallback_equals_the_vectorised_path(tmp_path):
    """Odometry whose frame ids change length (as another recorder may write) cannot be decoded
    by one byte layout; the fallback must give the same arrays."""
    store = default_typestore()
    rng = np.random.default_rng(3)
    quat = np.array([_unit_quat(rng) for _ in range(20)])
    pos, vel = rng.normal(size=(2, 20, 3))
    with RunBagWriter(tmp_path / "bag", 1) as writer:
        for k in range(20):
            writer.write_vehicle_state(0.1 * k, 1, pos[k], quat[k], vel[k], vel[k])
            odom = default_message(store, "nav_msgs/msg/Odometry")
            odom.header.stamp.sec, odom.header.stamp.nanosec = 0, 100_000_000 * k
            odom.header.frame_id = "world" if k % 2 else "map_frame"
            odom.pose.pose.position.x, odom.pose.pose.position.y, odom.pose.pose.position.z = pos[k]
            q = odom.pose.pose.orientation
            q.w, q.x, q.y, q.z = quat[k]
            lin = odom.twist.twist.linear
            lin.x, lin.y, lin.z = Rotation.from_quat(quat[k][[1, 2, 3, 0]]).inv().apply(vel[k])
            data = store.serialize_cdr(odom, "nav_msgs/msg/Odometry")
            writer.write_serialized(100_000_000 * k, "/other/state", "nav_msgs/msg/Odometry", data)
    bag = read_run(tmp_path / "bag")
    for topic in ("/uav1/state", "/other/state"):
        assert np.allclose(bag[topic]["position_m"], pos, atol=1e-15)
        assert np.allclose(bag[topic]["velocity_m_s"], vel, atol=1e-12)
        assert np.allclose(bag[topic].stamp_s, 0.1 * np.arange(20), atol=1e-9)


def test_fixed_layouts_pack_what_rosbags_deserialises():
    store = default_typestore()
    rng = np.random.default_rng(5)
    for typename in FIXED_FIELDS:
        size = 4 if typename == ACTUATOR_COMMAND else 0
        template = message_template(
            store, typename, "uav12/base_link", run_id="r1", kind="quadrotor", command_size=size
        )
        layout = FixedLayout(store, typename, template, fixed_paths(typename, size))
        n_float = sum(len(paths) for _, paths in fixed_fields(typename, size))
        values = [1234, 567_890_123, *rng.normal(size=n_float).tolist()]
        message = store.deserialize_cdr(bytes(layout.pack(values)), typename)
        for path, value in zip(fixed_paths(typename, size), values, strict=True):
            got = message
            for name in path.split("."):
                name, _, index = name.partition("[")
                got = getattr(got, name)[int(index[:-1])] if index else getattr(got, name)
            assert got == value, (typename, path)
        table = np.frombuffer(bytes(layout.pack(values)) * 3, dtype=np.uint8).reshape(3, -1)
        assert layout.matches(table) and np.array_equal(layout.unpack(table)[2], values)
        if hasattr(template, "run_id"):  # another run's messages are not of this layout
            other = message_template(
                store, typename, "uav12/base_link", run_id="r2", kind="quadrotor", command_size=size
            )
            raw = bytes(FixedLayout(store, typename, other, fixed_paths(typename, size)).pack(values))
            assert not layout.matches(np.frombuffer(raw, dtype=np.uint8).reshape(1, -1)), typename


# -- interrupted writers -----------------------------------------------------------------------


def _mcap_message_count(bag_dir: Path) -> int:
    (mcap_file,) = bag_dir.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_summary() is not None  # the file was finished: summary and footer
        return sum(1 for _ in reader.iter_decoded_messages())


def test_exception_inside_the_with_block_leaves_a_readable_bag(tmp_path):
    bag_dir = tmp_path / "crashed"
    with pytest.raises(RuntimeError, match="simulated"), RunBagWriter(bag_dir, 2) as writer:
        for k in range(100):
            writer.write_clock(k * 1e-3)
            writer.write_cmd_vel(k * 1e-3, 2, [1.0, 2.0, 3.0, 0.5])
        raise RuntimeError("simulated crash")
    assert _mcap_message_count(bag_dir) == 200
    bag = read_run(bag_dir)
    assert not bag.complete and len(bag["/uav2/cmd_vel"]) == 100
    assert np.array_equal(bag["/uav2/cmd_vel"]["v_c"][-1], [1.0, 2.0, 3.0, 0.5])


def test_ctrl_c_in_another_process_leaves_a_readable_bag(tmp_path):
    bag_dir, ready = tmp_path / "interrupted", tmp_path / "ready"
    script = textwrap.dedent(
        f"""
        import time
        from pathlib import Path
        from nsb_transport.bag import RunBagWriter
        with RunBagWriter(Path({str(bag_dir)!r}), 1) as writer:
            k = 0
            while True:
                writer.write_clock(k * 1e-3)
                k += 1
                if k == 500:
                    Path({str(ready)!r}).touch()
                if k > 500:
                    time.sleep(1e-4)
        """
    )
    child = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30.0
        while not ready.exists():
            assert child.poll() is None, child.stderr.read().decode()
            assert time.monotonic() < deadline, "writer process never got ready"
            time.sleep(0.02)
        child.send_signal(signal.SIGINT)
        _, stderr = child.communicate(timeout=30.0)
    finally:
        if child.poll() is None:
            child.kill()
    assert b"KeyboardInterrupt" in stderr
    assert _mcap_message_count(bag_dir) >= 500
    bag = read_run(bag_dir)
    assert not bag.complete
    assert np.all(np.diff(bag["/clock"].stamp_s) > 0)


# -- message definitions -------------------------------------------------------------------------


def test_msg_files_parse_with_rosidl_and_register_with_rosbags():
    from rosidl_adapter.parser import parse_message_file  # the ROS parser, pure Python

    assert find_msg_dir() == MSG_PKG / "msg"
    store = make_typestore(MSG_PKG / "msg")
    files = sorted((MSG_PKG / "msg").glob("*.msg"))
    assert {f"nsb_transport_msgs/msg/{f.stem}" for f in files} == set(OWN_TYPES)
    for path in files:
        spec = parse_message_file("nsb_transport_msgs", str(path))
        names = [name for name, _ in store.fielddefs[f"nsb_transport_msgs/msg/{path.stem}"][1]]
        assert names == [f.name for f in spec.fields]


def test_interface_package_lists_every_msg_file():
    cmake = (MSG_PKG / "CMakeLists.txt").read_text()
    listed = {line.strip().strip('"') for line in cmake.splitlines() if line.strip().startswith('"msg/')}
    assert listed == {f"msg/{p.name}" for p in (MSG_PKG / "msg").glob("*.msg")}
    assert "project(nsb_transport_msgs)" in cmake and "rosidl_generate_interfaces(${PROJECT_NAME}" in cmake
    package = ET.parse(MSG_PKG / "package.xml").getroot()
    assert package.get("format") == "3" and package.findtext("name") == "nsb_transport_msgs"
    assert package.findtext("member_of_group") == "rosidl_interface_packages"
    assert package.find("export").findtext("build_type") == "ament_cmake"
    assert {e.text for e in package.findall("buildtool_depend")} == {
        "ament_cmake",
        "rosidl_default_generators",
    }


@pytest.mark.parametrize(
    ("text", "complaint"),
    [
        ("std_msgs/Header header\nflot64 collective_rad\n", "unknown type"),
        ("float64 x y\n", "default value 'y' is not a valid float64"),
        ("uint8 MODE=\n", "does not parse"),
        ("float64 Norm_N\n", "invalid field name 'Norm_N'"),
        ("float64 x\nfloat64 x\n", "duplicate field names"),
    ],
)
def test_malformed_msg_file_gives_an_error_naming_it(tmp_path, text, complaint):
    msg_dir = tmp_path / "msg"
    shutil.copytree(MSG_PKG / "msg", msg_dir)
    (msg_dir / "Broken.msg").write_text(text)
    with pytest.raises(MsgDefinitionError, match=complaint) as info:
        make_typestore(msg_dir)
    assert "Broken.msg" in str(info.value)


# -- errors -------------------------------------------------------------------------------------


def test_reader_errors_name_the_path_or_topic(run, tmp_path):
    bag_dir, _ = run
    with pytest.raises(BagNotFoundError, match="nowhere"):
        read_run(tmp_path / "nowhere")
    with pytest.raises(TopicNotFoundError, match="/uav9/state"):
        read_run(bag_dir, topics=["/uav1/state", "/uav9/state"])
    with pytest.raises(TopicNotFoundError, match="/uav9/state"):
        read_run(bag_dir, topics=["/clock"])["/uav9/state"]
    broken = tmp_path / "broken"
    shutil.copytree(bag_dir, broken)
    (mcap_file,) = broken.glob("*.mcap")
    os.truncate(mcap_file, mcap_file.stat().st_size // 2)
    with pytest.raises(CorruptBagError, match="broken"):
        read_run(broken)
    (broken / "metadata.yaml").unlink()
    with pytest.raises(BagNotFoundError, match="killed"):
        read_run(broken)


def test_writer_rejects_bad_arguments(run, tmp_path):
    bag_dir, _ = run
    with pytest.raises(BagExistsError, match=str(bag_dir)):
        RunBagWriter(bag_dir, 2).open()
    with pytest.raises(ValueError, match="n_vehicles"):
        RunBagWriter(tmp_path / "a", 0)
    with pytest.raises(ValueError, match="compression"):
        RunBagWriter(tmp_path / "a", 1, compression="lz5")
    with RunBagWriter(tmp_path / "b", 2) as writer:
        with pytest.raises(ValueError, match="vehicle index"):
            writer.write_cmd_vel(0.0, 3, np.zeros(4))
        with pytest.raises(ValueError, match="vehicle index"):
            writer.write_cmd_vel(0.0, 0, np.zeros(4))
        with pytest.raises(ValueError, match="t_s"):
            writer.write_clock(-1.0)
        with pytest.raises(ValueError, match="vc4"):
            writer.write_cmd_vel(0.0, 1, np.zeros(3))
        with pytest.raises(ValueError, match="commands"):
            writer.write_actuator_cmd(0.0, 1, np.zeros(4))  # an X-Cell has five
        with pytest.raises(ValueError, match="one kind per vehicle"):
            RunBagWriter(tmp_path / "c", 2, kinds=["xcell60"])
        with pytest.raises(ValueError, match="unknown vehicle type"):
            RunBagWriter(tmp_path / "c", 1, kinds=["blimp"])
        with pytest.raises(ValueError, match="load_share"):
            writer.write_status(0.0, 0.0, np.zeros(2), 0.0, 0.0, np.zeros(3), np.zeros(2), [], 1.0)
        with pytest.raises(ValueError, match="active_pairs"):
            writer.write_status(0.0, 0.0, np.zeros(2), 0.0, 0.0, np.zeros(2), np.zeros(2), [[1, 3]], 1.0)
    assert len(read_run(tmp_path / "b")) == 0  # nothing valid was written


# -- the short write paths equal rosbags' own -------------------------------------------------


def _raw_messages(bag_dir: Path) -> dict[str, list[tuple[int, bytes]]]:
    """topic -> [(log time [ns], CDR bytes)] as the mcap reader finds them, in file order."""
    (mcap_file,) = bag_dir.glob("*.mcap")
    out: dict = defaultdict(list)
    with mcap_file.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            out[channel.topic].append((message.log_time, bytes(message.data)))
    return out


def test_status_and_scan_bytes_equal_rosbags_serialisation(tmp_path):
    store = default_typestore()
    types = store.types
    rng = np.random.default_rng(3)
    cases = []
    with RunBagWriter(tmp_path / "bag", 3) as writer:
        for k, (pairs, vehicles, hits) in enumerate(
            (([], [], 0), ([[1, 2]], [3], 7), ([[1, 2], [2, 3]], [1, 2], 40))
        ):
            t = 0.25 * (k + 1)
            status = dict(
                path_error_m=rng.random(),
                formation_error_m=rng.random(3),
                s_m=10.0 * k,
                nu_m_s=2.5,
                load_share=rng.dirichlet(np.ones(3)),
                load_share_target=np.full(3, 1.0 / 3.0),
                active_pairs=np.array(pairs, dtype=int).reshape(-1, 2),
                min_distance_m=3.0,
                obstacle_active_vehicles=vehicles,
                min_obstacle_distance_m=math.inf if not vehicles else 4.5,
            )
            writer.write_status(t, **status)
            points = rng.normal(size=(hits, 3))
            rng_m, az, el = rng.random(hits), rng.normal(size=hits), rng.normal(size=hits)
            writer.write_scan(t, 2, points, rng_m, az, el)
            cases.append((t, status, points, rng_m, az, el))
    raw = _raw_messages(tmp_path / "bag")
    for k, (t, status, points, rng_m, az, el) in enumerate(cases):
        sec, nanosec = divmod(round(t * 1e9), 1_000_000_000)
        header = types["std_msgs/msg/Header"](types["builtin_interfaces/msg/Time"](sec, nanosec), "world")
        expected = types["nsb_transport_msgs/msg/ControllerStatus"](
            header=header,
            run_id="",
            path_error_m=status["path_error_m"],
            formation_error_m=status["formation_error_m"],
            s_m=status["s_m"],
            nu_m_s=status["nu_m_s"],
            load_share=status["load_share"],
            load_share_target=status["load_share_target"],
            active_pairs=status["active_pairs"].reshape(-1).astype(np.uint32),
            min_distance_m=status["min_distance_m"],
            obstacle_active_vehicles=np.array(status["obstacle_active_vehicles"], dtype=np.uint32),
            min_obstacle_distance_m=status["min_obstacle_distance_m"],
        )
        serialized = store.serialize_cdr(
            expected, "nsb_transport_msgs/msg/ControllerStatus", little_endian=True
        )
        assert raw["/controller/status"][k][1] == bytes(serialized)
        table = np.zeros(len(points), dtype=CLOUD_DTYPE)
        for name, values in zip(("x", "y", "z"), points.T, strict=True):
            table[name] = values
        table["range"], table["azimuth"], table["elevation"] = rng_m, az, el
        field = types["sensor_msgs/msg/PointField"]
        cloud = types["sensor_msgs/msg/PointCloud2"](
            header=types["std_msgs/msg/Header"](
                types["builtin_interfaces/msg/Time"](sec, nanosec), "uav2/lidar"
            ),
            height=1,
            width=len(points),
            fields=[field(name, offset, kind, 1) for name, offset, kind in CLOUD_FIELDS],
            is_bigendian=False,
            point_step=40,
            row_step=40 * len(points),
            data=table.view(np.uint8).ravel(),
            is_dense=True,
        )
        serialized = store.serialize_cdr(cloud, "sensor_msgs/msg/PointCloud2", little_endian=True)
        assert raw["/uav2/lidar/points"][k][1] == bytes(serialized)


def test_all_vehicle_writes_equal_per_vehicle_writes(tmp_path):
    rng = np.random.default_rng(5)
    n = 3
    steps = []
    for k in range(20):
        quat = rng.normal(size=(n, 4))
        steps.append(
            dict(
                t=0.02 * k,
                pos=rng.normal(size=(n, 3)),
                vel=rng.normal(size=(n, 3)),
                quat=quat / np.linalg.norm(quat, axis=1, keepdims=True),
                rates=rng.normal(size=(n, 3)),
                rotor=rng.random(n) * 170.0,
                a1=rng.normal(size=n),
                b1=rng.normal(size=n),
                euler=rng.normal(size=(n, 3)),
                force=rng.normal(size=(n, 3)),
                norm=rng.random(n),
                filtered=rng.random(n),
                v_c=rng.normal(size=(n, 4)),
                servo=rng.normal(size=(n, 5)),
            )
        )
    kinds = ("quadrotor", "xcell60", "quadrotor")
    with RunBagWriter(tmp_path / "all", n, kinds=kinds) as writer:
        for s in steps:
            writer.write_compact_states(
                s["t"], s["pos"], s["vel"], s["quat"], s["rates"], s["rotor"], s["a1"], s["b1"], s["euler"]
            )
            writer.write_vehicle_states(s["t"], s["pos"], s["quat"], s["vel"], s["rates"])
            writer.write_cable_forces(s["t"], s["force"], s["norm"], s["filtered"])
            writer.write_cmd_vels(s["t"], s["v_c"])
            writer.write_actuator_cmds(s["t"], s["servo"])  # rows cut to each kind's commands
    with RunBagWriter(tmp_path / "each", n, kinds=kinds) as writer:
        for s in steps:
            for i in range(n):
                writer.write_compact_state(
                    s["t"],
                    i + 1,
                    s["pos"][i],
                    s["vel"][i],
                    s["quat"][i],
                    s["rates"][i],
                    s["rotor"][i],
                    s["a1"][i],
                    s["b1"][i],
                    s["euler"][i],
                )
                writer.write_vehicle_state(
                    s["t"], i + 1, s["pos"][i], s["quat"][i], s["vel"][i], s["rates"][i]
                )
                writer.write_cable_force(s["t"], i + 1, s["force"][i], s["norm"][i], s["filtered"][i])
                writer.write_cmd_vel(s["t"], i + 1, s["v_c"][i])
                writer.write_actuator_cmd(s["t"], i + 1, s["servo"][i][: 4 if kinds[i] == "quadrotor" else 5])
    every, each = _raw_messages(tmp_path / "all"), _raw_messages(tmp_path / "each")
    assert len(every) == 6 * n
    assert every == each
    with RunBagWriter(tmp_path / "bad", n) as writer, pytest.raises(ValueError, match="vel_enu"):
        writer.write_compact_states(
            0.0,
            np.zeros((n, 3)),
            np.zeros((n - 1, 3)),
            *[np.zeros((n, 4)), np.zeros((n, 3))],
            *[np.zeros(n)] * 3,
            np.zeros((n, 3)),
        )


def test_message_appender_writes_the_file_rosbags_writes(tmp_path):
    """The short append path leaves a byte-identical MCAP file (chunks closing included)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.rosbag2.storage_mcap import McapWriter

    from nsb_transport.bag.mcap_append import MessageAppender, appender_supported

    store = default_typestore()
    rng = np.random.default_rng(11)
    payloads = [
        rng.integers(0, 256, size=int(rng.integers(20, 40_000)), dtype=np.uint8).tobytes() for _ in range(120)
    ]
    files = []
    for name, fast in (("plain", False), ("appended", True)):
        bag = tmp_path / name
        bag.mkdir()
        writer = Writer(bag / "bag", version=9, storage_plugin=StoragePlugin.MCAP)
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        writer.open()
        assert isinstance(writer.storage, McapWriter) and appender_supported(writer.storage)
        connections = [
            writer.add_connection(f"/t{j}", "std_msgs/msg/String", typestore=store) for j in range(3)
        ]
        appender = MessageAppender(writer.storage)
        for k in range(0, len(payloads), 3):  # batches of three at one time, some out of order
            time_ns = 1_000_000 * (k + 10 if k % 7 else k)
            batch = payloads[k : k + 3]
            if not fast:
                for connection, data in zip(connections[: len(batch)], batch, strict=True):
                    writer.storage.write(connection, time_ns, data)
            elif k % 2:
                appender.write_many(connections[: len(batch)], [time_ns] * len(batch), batch)
            else:
                for connection, data in zip(connections[: len(batch)], batch, strict=True):
                    appender.write(connection, time_ns, data)
            for connection in connections[: len(batch)]:
                writer.counts[connection.id] += 1
        writer.close()
        files.append((bag / "bag" / "bag.mcap").read_bytes())
    assert len(files[0]) > 2 * 2**20  # chunks were closed on the way
    assert files[0] == files[1]


# The X-Cell state message of bags before VehicleState / ActuatorCommand (commit 51d14db).
OLD_HELICOPTER_STATE = """std_msgs/Header header
geometry_msgs/Point position
geometry_msgs/Vector3 velocity
geometry_msgs/Quaternion orientation
geometry_msgs/Vector3 body_rates
float64 rotor_speed_rad_s
float64 flap_a1_rad
float64 flap_b1_rad
float64 roll_rad
float64 pitch_rad
float64 yaw_rad
"""


def test_a_bag_of_the_old_messages_is_refused_in_one_line(tmp_path):
    """A bag with the old HelicopterState: the reader, ``info``, ``plot`` and ``replay`` say in one
    line that it is of the old layout, and the CLI exits 2."""
    import json
    import subprocess
    import sys

    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    old = "nsb_transport_msgs/msg/HelicopterState"
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(OLD_HELICOPTER_STATE, old))
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    with Writer(run_dir / "bag", version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection("/uav1/state_compact", old, typestore=store)
        message = default_message(store, old)
        message.rotor_speed_rad_s = 160.0
        writer.write(connection, 1_000, store.serialize_cdr(message, old))
    with pytest.raises(OldBagLayoutError, match="old message layout.*HelicopterState"):
        read_run(run_dir / "bag")
    summary = {"scenario": "paper", "complete": True, "n_vehicles": 1, "zones": [], "scene": {}}
    (run_dir / "summary.json").write_text(json.dumps(summary))
    for command in (["info", str(run_dir)], ["plot", str(run_dir)], ["replay", str(run_dir)]):
        done = subprocess.run(
            [sys.executable, "-m", "nsb_transport.cli", *command], capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 2, (command, done.stdout, done.stderr)
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and "old message layout" in lines[0], (command, done.stderr)
