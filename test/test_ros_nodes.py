"""The graph's nodes in one process (issue 5): topics, types, rates, namespaces, parameters, under
a SingleThreadedExecutor, the EventsExecutor and the nodes' own WaitSetExecutor, and lockstep
equal to the embedded loop."""

import itertools
import json
import math
import os
import signal
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("nsb_transport_msgs.msg")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from adaptation_node.adaptation_node import AdaptationNode  # noqa: E402
from controller_node.controller_node import ControllerNode  # noqa: E402
from nsb_ros import convert as cv  # noqa: E402
from nsb_ros import lockstep as ls  # noqa: E402
from nsb_ros.wait_set_executor import WaitSetExecutor  # noqa: E402
from nsb_transport.bag import decode_scan  # noqa: E402
from nsb_transport.composition import build_loop  # noqa: E402
from nsb_transport.scenario import load_scenario  # noqa: E402
from sim_node.sim_node import SimNode  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = str(ROOT / "scenarios" / "hover_unequal_load.yaml")
RUN_S = 0.2
N = 4
_DOMAINS = itertools.count(100 + 10 * (os.getpid() % 10))  # one ROS_DOMAIN_ID per test


@pytest.fixture
def context():
    ctx = rclpy.Context()
    domain = next(_DOMAINS)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    rclpy.init(context=ctx, domain_id=domain)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _param(name, value):
    return Parameter(name, value=value)


def _graph(ctx, executor_cls):
    sc = [_param("scenario", SCENARIO)]
    waited = [ls.CONTROLLER_NODE] + [ls.adaptation_node_name(i) for i in range(1, N + 1)]
    sim = SimNode(
        context=ctx,
        parameter_overrides=sc
        + [_param("duration_s", RUN_S), _param("wait_for_nodes", waited), _param("startup_timeout_s", 10.0)],
    )
    controller = ControllerNode(context=ctx, parameter_overrides=sc)
    # Vehicles 1..3 from their namespace, vehicle 4 from its parameter.
    adapters = [AdaptationNode(f"/uav{i}", context=ctx, parameter_overrides=sc) for i in range(1, N)]
    adapters.append(AdaptationNode(f"/uav{N}", N, context=ctx, parameter_overrides=sc))
    probe = rclpy.create_node("probe", context=ctx)
    received: dict[str, list] = {}

    def keep(topic):
        return lambda m: received.setdefault(topic, []).append(m)

    qos = ls.graph_qos()
    for topic, msg_type in [
        (ls.vehicle_topic(1, "state_compact"), cv.VehicleState),
        (ls.vehicle_topic(2, "servo_cmd"), cv.ActuatorCommand),
        (ls.vehicle_topic(4, "servo_cmd"), cv.ActuatorCommand),
        (ls.vehicle_topic(3, "cmd_vel"), cv.TwistStamped),
        (ls.vehicle_topic(1, "lidar/points"), cv.PointCloud2),
        (ls.vehicle_topic(1, "state"), cv.Odometry),
        (ls.STATUS_TOPIC, cv.ControllerStatus),
        (ls.CLOCK_TOPIC, cv.Clock),
        (ls.TICK_TOPIC, cv.LockstepTick),
    ]:
        probe.create_subscription(msg_type, topic, keep(topic), qos)
    executor = executor_cls(context=ctx)
    nodes = [sim, controller, *adapters, probe]
    for node in nodes:
        executor.add_node(node)
    return sim, controller, adapters, probe, executor, nodes, received


@pytest.mark.parametrize("executor_cls", [SingleThreadedExecutor, EventsExecutor, WaitSetExecutor])
def test_lockstep_graph_in_one_process_equals_the_embedded_loop(context, executor_cls):
    sim, controller, adapters, probe, executor, nodes, received = _graph(context, executor_cls)
    sigint_handler = signal.getsignal(signal.SIGINT)
    try:
        assert sim.run(executor) == 0
        # The node ignores SIGINT only while it writes its summary: this process (and every
        # process it starts later) gets its handler back.
        assert signal.getsignal(signal.SIGINT) is sigint_handler
        for _ in range(100):  # let the probe take the last messages (one callback a spin)
            executor.spin_once(timeout_sec=0.01)
        # Namespaces and vehicles.
        assert [a.get_fully_qualified_name() for a in adapters] == [
            ls.adaptation_node_name(i) for i in range(1, 5)
        ]
        assert [a.vehicle for a in adapters] == [1, 2, 3, 4]
        assert all(n.get_parameter("use_sim_time").value for n in (controller, *adapters))
        # Topic types as the graph sees them.
        types = dict(probe.get_topic_names_and_types())
        assert types["/uav1/state_compact"] == ["nsb_transport_msgs/msg/VehicleState"]
        assert types["/uav2/servo_cmd"] == ["nsb_transport_msgs/msg/ActuatorCommand"]
        assert types["/uav3/cmd_vel"] == ["geometry_msgs/msg/TwistStamped"]
        assert types["/uav1/lidar/points"] == ["sensor_msgs/msg/PointCloud2"]
        assert types["/lockstep/tick"] == ["nsb_transport_msgs/msg/LockstepTick"]
        # Rates: states and servo commands every 2 ms period, v_c and status at 60 Hz.
        periods = round(RUN_S / 0.002)
        stamps = np.array([cv.time_ns(m.header.stamp) for m in received["/uav1/state_compact"]])
        # Every period's state, then the state the run ended in (a sample at 0.2 s).
        assert len(stamps) == periods + 1 and np.all(np.diff(stamps) == 2_000_000)
        for topic in ("/uav2/servo_cmd", "/uav4/servo_cmd"):
            servo = np.array([cv.time_ns(m.header.stamp) for m in received[topic]])
            # One answer per period, stamped with its state; none to the end state (0.2 s is
            # a controller tick: an adaptation node waits for a v_c that never comes).
            assert np.array_equal(servo, stamps[:-1])
        cmd = np.array([cv.time_ns(m.header.stamp) for m in received["/uav3/cmd_vel"]]) / 1e9
        assert len(cmd) == math.ceil(RUN_S * 60 - 1e-9)
        assert np.all(np.isin(np.round(np.diff(cmd), 9), [0.016, 0.018]))
        assert len(received["/controller/status"]) == len(cmd)
        # Samples from the start to the end, both included.
        assert len(received["/uav1/state"]) == math.floor(RUN_S * sim.scenario.record.viewer_hz + 1e-9) + 1
        # /clock at its 50 Hz default; a tick at every controller period, then the final one.
        assert len(received["/clock"]) == math.floor(RUN_S * 50 + 1e-9) + 1
        ticks = received["/lockstep/tick"]
        assert [cv.time_ns(m.header.stamp) for m in ticks[:-1]] == list(np.round(cmd * 1e9).astype(int))
        assert ticks[-1].final and not any(m.final for m in ticks[:-1])
        # LiDAR clouds carry float64 ranges and stay readable by the bag layer's decoder.
        lidar_hz = sim.scenario.lidar.rate_hz
        clouds = received["/uav1/lidar/points"]
        assert len(clouds) == math.floor(RUN_S * lidar_hz + 1e-9) + 1  # at 0, 1/rate, ... the end
        rng, az, el = cv.cloud_scan(clouds[-1])
        assert rng.dtype == np.float64 and len(rng) == clouds[-1].width > 0
        assert np.allclose(rng, np.linalg.norm(decode_scan(clouds[-1]).points_m, axis=1), atol=1e-3)

        loop = build_loop(load_scenario(SCENARIO))
        loop.run(RUN_S, sample_period_s=0.01)
        assert np.abs(loop.testbed.states - sim.tb.states).max() < 1e-9
        assert np.abs(loop.testbed.payload_position_enu() - sim.tb.payload_position_enu()).max() < 1e-9
        assert controller.updates == len(cmd)
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()


def test_parameters_are_checked(context):
    with pytest.raises(ValueError, match="scenario"):
        AdaptationNode("/uav1", context=context)
    with pytest.raises(ValueError, match="vehicle"):
        AdaptationNode(context=context, parameter_overrides=[_param("scenario", SCENARIO)])
    with pytest.raises(ValueError, match="vehicle must be in 1..4"):
        AdaptationNode("/uav7", context=context, parameter_overrides=[_param("scenario", SCENARIO)])
    with pytest.raises(ValueError, match="mode"):
        ControllerNode(
            context=context, parameter_overrides=[_param("scenario", SCENARIO), _param("mode", "fast")]
        )


def test_messages_carry_the_library_numbers_exactly():
    from rclpy.serialization import deserialize_message, serialize_message

    from nsb_ros import wire

    euler = (0.1 / 3.0, -math.pi / 7.0, 2.0 / 3.0)
    codec = wire.vehicle_state("quadrotor", "run-a")
    data = cv.vehicle_state_bytes(
        codec, 123_000_000, [1.0, 2.0, 3.0], [0.1, 0.2, 0.3], [0.5, 0.5, -0.5, 0.5], [0.01, 0.02, 0.03],
        167.0, 0.001, -0.002, euler,
    )  # fmt: skip
    # The bytes are a VehicleState to rclpy, with the quaternion's scalar where ROS puts it.
    msg = deserialize_message(data, cv.VehicleState)
    assert (msg.orientation.w, msg.orientation.y, msg.flap_b1_rad) == (0.5, -0.5, -0.002)
    assert (msg.kind, msg.run_id) == ("quadrotor", "run-a")
    assert msg.header.frame_id == "world" and cv.time_ns(msg.header.stamp) == 123_000_000
    # Read back from the template's bytes and from rclpy's own serialisation alike.
    for raw in (data, serialize_message(msg)):
        vs = cv.adaptation_input(codec.unpack(raw))
        assert (vs.roll_rad, vs.pitch_rad, vs.yaw_rad) == euler
        assert vs.position_m == (1.0, 2.0, 3.0) and vs.rotor_speed_rad_s == 167.0
    # Another frame id changes the size: rclpy deserialises it instead.
    msg.header.frame_id = "map_frame"
    assert wire.stamp_of(codec.unpack(serialize_message(msg))) == 123_000_000
    # Another run's state (an id of the same length: the template's size) or another kind's.
    msg.header.frame_id, msg.run_id = "world", "run-b"
    with pytest.raises(wire.ForeignRunError, match="foreign run 'run-b'.*a VehicleState") as foreign:
        codec.unpack(serialize_message(msg))
    assert (foreign.value.run_id, foreign.value.expected) == ("run-b", "run-a")
    msg.run_id, msg.kind = "run-a", "xcell60"
    with pytest.raises(ValueError, match="xcell60"):
        codec.unpack(serialize_message(msg))
    # Actuator commands: an X-Cell's five, a quadrotor's four, each read back exactly.
    for kind, command in (
        ("xcell60", [0.1 / 3.0, -0.05, 0.02, 0.3, 167.0]),
        ("quadrotor", [0.4, 0.5, 1 / 3, 0.6]),
    ):
        actuator = wire.actuator_command(2, kind, "run-a")
        servo_msg = deserialize_message(cv.actuator_bytes(actuator, 0, command), cv.ActuatorCommand)
        assert servo_msg.header.frame_id == "uav2/base_link" and servo_msg.kind == kind
        assert list(servo_msg.command) == command
        assert np.array_equal(cv.actuator_array(actuator.unpack(serialize_message(servo_msg))), command)
        with pytest.MonkeyPatch.context() as patch:  # the template's bytes: no rclpy at all
            patch.setattr(wire, "deserialize_message", None)
            assert np.array_equal(
                cv.actuator_array(actuator.unpack(cv.actuator_bytes(actuator, 0, command))), command
            )
    servo_msg.command = [0.5] * 5
    with pytest.raises(ValueError, match="5 commands"):
        actuator.unpack(serialize_message(servo_msg))
    v_c = [1.0 / 3.0, -2.0 / 7.0, 0.5, math.pi / 100.0]
    twist = deserialize_message(cv.cmd_vel_bytes(0, v_c), cv.TwistStamped)
    assert twist.twist.angular.z == v_c[3] and twist.twist.angular.x == 0.0
    assert np.array_equal(cv.cmd_vel_array(wire.twist_stamped().unpack(cv.cmd_vel_bytes(0, v_c))), v_c)
    odom = deserialize_message(
        cv.vehicle_odometry_bytes(0, 1, [0, 0, 0], [0.0, 0, 0, 1.0], [1.0, 0, 0], [0] * 3), cv.Odometry
    )
    assert odom.child_frame_id == "uav1/base_link"
    assert np.allclose([odom.twist.twist.linear.x, odom.twist.twist.linear.y], [-1.0, 0.0])  # yaw 180 deg
    rng = np.array([1.0 / 3.0, 7.123456789012345])
    az, el = np.array([0.1, -0.2]) / 3.0, np.array([0.05, 0.0])
    pts = np.column_stack((rng * np.cos(az), rng * np.sin(az), np.zeros(2)))
    cloud = deserialize_message(cv.cloud_bytes(0, 1, pts, rng, az, el), cv.PointCloud2)
    assert cloud.header.frame_id == "uav1/lidar" and cloud.width == 2
    out = cv.cloud_scan(cloud)
    assert all(np.array_equal(a, b) for a, b in zip(out, (rng, az, el), strict=True))


_PARAMETER_NODE = """
import sys
import rclpy
from std_msgs.msg import Float64
from nsb_ros.wait_set_executor import WaitSetExecutor

rclpy.init()
node = rclpy.create_node("tuned")
node.declare_parameter("gain", 1.0)
pong = node.create_publisher(Float64, "/pong", 10)
node.create_subscription(
    Float64, "/ping", lambda m: pong.publish(Float64(data=m.data * node.get_parameter("gain").value)), 10
)
executor = WaitSetExecutor()
executor.add_node(node)
try:
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)
except KeyboardInterrupt:
    pass
"""


def test_wait_set_executor_serves_set_parameters_from_another_process(context):
    """``set_parameters`` on /tuned/set_parameters (a client here, the node in a child process on a
    WaitSetExecutor) is answered and changes what the node computes."""
    import subprocess
    import sys
    import time

    from rcl_interfaces.srv import SetParameters
    from std_msgs.msg import Float64

    domain = str(context.get_domain_id())
    env = dict(os.environ, ROS_DOMAIN_ID=domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    child = subprocess.Popen([sys.executable, "-c", _PARAMETER_NODE], env=env, cwd=ROOT)
    node = rclpy.create_node("tuner", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    got: list[float] = []
    node.create_subscription(Float64, "/pong", lambda m: got.append(m.data), 10)
    ping = node.create_publisher(Float64, "/ping", 10)
    client = node.create_client(SetParameters, "/tuned/set_parameters")

    def answer(value: float, stale: tuple[float, ...] = ()) -> float:
        """Ping ``value`` until a pong arrives that is not a late answer (``stale``) to earlier
        pings; its value."""
        deadline = time.monotonic() + 30.0
        while not (fresh := [v for v in got if v not in stale]):
            assert time.monotonic() < deadline and child.poll() is None
            if ping.get_subscription_count() and node.count_publishers("/pong"):
                ping.publish(Float64(data=value))
            executor.spin_once(timeout_sec=0.1)
        return fresh[0]

    try:
        assert answer(2.0) == 2.0
        assert client.wait_for_service(timeout_sec=30.0)
        future = client.call_async(
            SetParameters.Request(parameters=[Parameter("gain", value=3.5).to_parameter_msg()])
        )
        executor.spin_until_future_complete(future, timeout_sec=30.0)
        assert future.done() and [r.successful for r in future.result().results] == [True]
        assert answer(5.0, stale=(2.0,)) == 17.5  # 5.0 if the request had not been served
    finally:
        child.terminate()
        child.wait(timeout=20)
        node.destroy_node()


def test_a_graph_that_never_comes_up_ends_with_a_summary_naming_what_is_missing(context, tmp_path):
    """The simulator waits ``startup_timeout_s`` for its nodes; past it the run ends with exit
    status 1 and a summary whose error names the missing subscriptions (it was a traceback)."""
    sim = SimNode(
        context=context,
        parameter_overrides=[
            _param("scenario", SCENARIO),
            _param("duration_s", RUN_S),
            _param("wait_for_nodes", [ls.CONTROLLER_NODE]),
            _param("startup_timeout_s", 1.0),
            _param("run_dir", str(tmp_path)),
        ],
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(sim)
    try:
        assert sim.run(executor) == 1
    finally:
        executor.shutdown()
        sim.destroy_node()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["complete"] is False and summary["sim_time_s"] == 0.0
    assert "did not come up within 1 s" in summary["error"] and ls.CONTROLLER_NODE in summary["error"]


@pytest.mark.parametrize("run_id", ["26670651", "1234e567", "ab12cd34"])
def test_the_launchers_parameters_reach_a_node_with_their_types(run_id, tmp_path):
    """rclpy reads `-p key:=value` as YAML: the launcher quotes strings, so a run id of digits
    (or digits around an e) stays a string, and numbers, booleans and lists keep their types."""
    from nsb_ros.launch import _params

    scenario = str(tmp_path / "it's here.yaml")
    values = {"run_id": run_id, "scenario": scenario, "duration_s": 2.5, "clock_hz": 50, "record": True}
    values["wait_for_nodes"] = ["/controller", "/uav1/adaptation"]
    ctx = rclpy.Context()
    rclpy.init(args=["probe", "--ros-args", *_params(**values)], context=ctx, domain_id=next(_DOMAINS))
    try:
        node = rclpy.create_node("probe", context=ctx)
        got = {
            key: node.declare_parameter(key, type(value)() if not isinstance(value, list) else [""]).value
            for key, value in values.items()
        }
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert got == values
