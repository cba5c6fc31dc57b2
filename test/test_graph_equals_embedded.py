"""A lockstep node-graph run (separate processes, real DDS) records the same bag as the embedded
runner (issue 10, item 1): every field of every message of every topic both record (LiDAR clouds,
transforms and scene included), over 20 s of the paper's scenario and 10 s of a mixed fleet (two
X-Cells, two quadrotors: issue 10, item 5), each bag read back with the independent `mcap`
reader and its decoder."""

import dataclasses
import io
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
pytest.importorskip("nsb_transport_msgs.msg")

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from nsb_ros import launch  # noqa: E402
from nsb_transport.runner import run_scenario  # noqa: E402
from nsb_transport.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper.yaml"
DURATION_S = 20.0
N = 4
MIXED_DURATION_S = 10.0
MIXED_KINDS = ["xcell60", "quadrotor"] * 2

# Topics only the graph records, and why the embedded runner has none.
GRAPH_ONLY = {
    "/lockstep/tick": "the lockstep protocol's period markers: one process needs no protocol",
    "/sim/events": "real-time fallback events: none in lockstep, and the embedded runner has no fallback",
    **{
        f"/uav{i}/state_telemetry": "the controller's link (state_compact at its ticks, so it is not woken "
        "500 times a second): a transport copy, compared with state_compact below"
        for i in range(1, N + 1)
    },
}
# Topics the graph sends more often than the recording rate, because other nodes need them: the
# embedded bag holds them at the recording rate, each message also in the graph's bag.
SUBSAMPLED = {
    **{f"/uav{i}/state_compact": "the adaptation nodes' input, every period" for i in range(1, N + 1)},
    **{f"/uav{i}/servo_cmd": "the adaptation nodes' answers, every period" for i in range(1, N + 1)},
    **{f"/uav{i}/cable_force_reading": "the controller's input, also at its ticks" for i in range(1, N + 1)},
    "/payload/state": "the controller's input, also at its ticks",
}


def _plain(value: object) -> object:
    """A decoded message as nested lists and tuples of (field, value), NaN as a string."""
    if hasattr(value, "__slots__"):
        return tuple((name, _plain(getattr(value, name))) for name in value.__slots__)
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    return value


def _stamp_ns(message: object) -> int:
    stamp = message.clock if hasattr(message, "clock") else None
    if stamp is None:
        if hasattr(message, "markers"):
            header = message.markers[0].header
        elif hasattr(message, "transforms"):
            header = message.transforms[0].header
        else:
            header = message.header
        stamp = header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _read_bag(bag_dir: Path) -> dict[str, dict[int, object]]:
    """topic -> {stamp [ns]: the message as plain data}, with the `mcap` reader."""
    (mcap_file,) = bag_dir.glob("*.mcap")
    topics: dict[str, dict[int, object]] = {}
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            by_stamp = topics.setdefault(channel.topic, {})
            ns = _stamp_ns(decoded)
            assert ns not in by_stamp, f"{channel.topic}: two messages stamped {ns} ns"
            by_stamp[ns] = _plain(decoded)
    return topics


def _mixed_scenario(root: Path) -> Path:
    """paper_quadrotors.yaml flown by two X-Cells and two quadrotors."""
    data = yaml.safe_load((ROOT / "scenarios" / "paper_quadrotors.yaml").read_text())
    data["vehicles"]["type"] = MIXED_KINDS
    data["name"] = "paper_mixed"
    path = root / "paper_mixed.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope="module", params=["paper", "mixed"])
def bags(request, tmp_path_factory):
    root = tmp_path_factory.mktemp(f"graph_vs_embedded_{request.param}")
    if request.param == "paper":
        scenario_path, duration_s, kinds = SCENARIO, DURATION_S, ["xcell60"] * N
    else:
        scenario_path, duration_s, kinds = _mixed_scenario(root), MIXED_DURATION_S, MIXED_KINDS
    graph_dir = root / "graph"
    graph_dir.mkdir()
    graph = launch.start_graph(scenario_path, graph_dir, duration_s=duration_s, compose_adaptation=True)
    try:
        assert launch.supervise(graph, drain_s=0.5) == 0
    finally:
        codes = graph.stop()
        graph.close()
    assert all(code == 0 for code in codes.values()), codes
    scenario = dataclasses.replace(load_scenario(scenario_path), duration_s=duration_s)
    # The graph's run id: the messages of the two runs then differ in nothing else.
    result = run_scenario(
        scenario, root / "embedded", plot=False, progress_stream=io.StringIO(), run_id=graph.run_id
    )
    assert result.error is None
    return _read_bag(graph_dir / "bag"), _read_bag(root / "embedded" / "bag"), duration_s, kinds


def test_graph_records_what_the_embedded_runner_records_field_by_field(bags):
    graph, embedded, duration_s, _ = bags
    assert set(graph) - set(embedded) == set(GRAPH_ONLY) - ({"/sim/events"} - set(graph))
    assert set(embedded) <= set(graph)  # no topic only the embedded runner records
    for topic, messages in embedded.items():
        theirs = graph[topic]
        if topic in SUBSAMPLED:
            assert set(messages) <= set(theirs), topic
        else:
            assert set(messages) == set(theirs), topic
        for ns, message in messages.items():
            assert message == theirs[ns], f"{topic} at {ns} ns"
    # Every sample of the recording rates is there: 50 Hz states from the start to the end
    # (the commands of a period are recorded with the state it led to, so the first state has
    # none), 60 Hz v_c; the graph sends every period's state and the one the run ended in.
    assert len(embedded["/uav1/state_compact"]) == round(duration_s * 50) + 1
    assert len(embedded["/uav1/servo_cmd"]) == round(duration_s * 50)
    assert len(embedded["/uav1/cmd_vel"]) == math.ceil(duration_s * 60 - 1e-9)
    assert len(graph["/uav1/state_compact"]) == round(duration_s / 0.002) + 1
    # The viewer's streams: /tf at 20 Hz and at each new scan (10 Hz, on the same samples), the
    # scene and the static transforms at 0.5 Hz, cables and payload at 5 Hz.
    assert len(embedded["/tf"]) == round(duration_s * 20) + 1
    assert len(embedded["/scene"]) == len(embedded["/tf_static"]) == round(duration_s * 0.5) + 1
    assert len(embedded["/markers"]) == round(duration_s * 5) + 1


def test_each_vehicle_sends_its_own_kinds_messages(bags):
    """Every state and command says its vehicle's kind and the run's id; a command has that
    kind's length."""
    graph, embedded, _, kinds = bags
    run_ids = {dict(m)["run_id"] for m in graph["/uav1/state_compact"].values()}
    assert len(run_ids) == 1 and len(run_ids.pop()) == 8  # the launcher's id, one for the run
    for bag in (graph, embedded):
        for i, kind in enumerate(kinds, start=1):
            assert {dict(m)["kind"] for m in bag[f"/uav{i}/state_compact"].values()} == {kind}
            commands = [dict(m) for m in bag[f"/uav{i}/servo_cmd"].values()]
            assert {c["kind"] for c in commands} == {kind}
            assert {len(c["command"]) for c in commands} == {5 if kind == "xcell60" else 4}


def test_the_recorded_filtered_force_is_the_controllers_moving_average(bags):
    """filtered_norm_n in both bags: the controller's filtered norm, not the raw one; it lags
    the raw norm and is smoother."""
    _, embedded, _, _ = bags
    readings = embedded["/uav1/cable_force_reading"]
    norm = np.array([dict(m)["norm_n"] for m in readings.values()])
    filtered = np.array([dict(m)["filtered_norm_n"] for m in readings.values()])
    assert not np.array_equal(norm, filtered)
    assert np.abs(np.diff(filtered)).sum() < np.abs(np.diff(norm)).sum()


def test_the_controllers_state_link_carries_the_states(bags):
    graph, _, duration_s, _ = bags
    for i in range(1, N + 1):
        telemetry, states = graph[f"/uav{i}/state_telemetry"], graph[f"/uav{i}/state_compact"]
        assert len(telemetry) == math.ceil(duration_s * 60 - 1e-9)
        assert all(states[ns] == message for ns, message in telemetry.items())
