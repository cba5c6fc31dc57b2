"""The node graph as separate processes (issue 5): a lockstep run end to end against the embedded
runner, a quadrotor fleet launched with `nsb-transport launch` (issue 10, item 5), and an
adaptation node killed mid-run in real time."""

import dataclasses
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
pytest.importorskip("nsb_transport_msgs.msg")

from nsb_ros import launch  # noqa: E402
from nsb_transport.bag import read_run  # noqa: E402
from nsb_transport.runner import run_scenario  # noqa: E402
from nsb_transport.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "hover_unequal_load.yaml"
DOMAIN = 160 + os.getpid() % 30  # this run's ROS_DOMAIN_ID base; each test adds its own offset


def _launch(run_dir: Path, domain: int, mode: str, duration_s: float, **kw) -> launch.Graph:
    run_dir.mkdir(parents=True)
    return launch.start_graph(SCENARIO, run_dir, mode=mode, domain_id=domain, duration_s=duration_s, **kw)


def _samples(duration_s: float, rate_hz: float) -> int:
    """Samples at ``rate_hz`` from the start to the end of a run of ``duration_s``, both included."""
    return int(np.floor(duration_s * rate_hz + 1e-9)) + 1


def _ns(stamps_s: np.ndarray) -> np.ndarray:
    return np.round(stamps_s * 1e9).astype(np.int64)


def test_lockstep_launch_records_every_topic_and_equals_the_embedded_runner(tmp_path):
    duration = 0.6
    run_dir = tmp_path / "graph"
    graph = _launch(run_dir, DOMAIN, "lockstep", duration, compose_adaptation=True)
    try:
        assert launch.supervise(graph, drain_s=0.5) == 0
    finally:
        codes = graph.stop()
    assert all(code == 0 for code in codes.values()), codes
    summary = launch.finish_run(run_dir, record=True, plot=False)
    assert summary["complete"] and summary["graph"]["mode"] == "lockstep"
    assert (run_dir / "summary.json").exists() and (run_dir / "bag" / "metadata.yaml").exists()

    bag = read_run(run_dir / "bag")
    periods = round(duration / 0.002)
    sc = load_scenario(SCENARIO)
    for i in range(1, 5):
        # Every period's state and its answer; the state the run ended in (a 50 Hz sample at
        # 0.6 s, a controller tick: no answer) closes the states.
        for topic, count in (("state_compact", periods + 1), ("servo_cmd", periods)):
            series = bag[f"/uav{i}/{topic}"]
            assert len(series) == count and np.all(np.diff(_ns(series.stamp_s)) == 2_000_000)
        assert len(bag[f"/uav{i}/cmd_vel"]) == int(np.ceil(duration * 60 - 1e-9))
        assert len(bag[f"/uav{i}/state"]) == _samples(duration, sc.record.viewer_hz)
        assert len(bag[f"/uav{i}/lidar/points"]) == _samples(duration, sc.lidar.rate_hz)
    assert len(bag["/clock"]) == _samples(duration, 50.0)  # clock_hz default
    for i in range(1, 5):  # the controller's copy of the states: at its ticks only
        assert np.array_equal(_ns(bag[f"/uav{i}/state_telemetry"].stamp_s), _ns(bag["/uav1/cmd_vel"].stamp_s))
    assert len(bag["/controller/status"]) == len(bag["/uav1/cmd_vel"])
    assert len(bag["/markers"]) == _samples(duration, sc.record.markers_hz)
    assert summary["message_counts"]["/uav1/state_compact"] == periods + 1

    embedded = tmp_path / "embedded"
    run_scenario(
        dataclasses.replace(sc, duration_s=duration), embedded, plot=False, progress_stream=io.StringIO()
    )
    ref = read_run(embedded / "bag")
    for topic in ["/payload/state"] + [f"/uav{i}/state_compact" for i in range(1, 5)]:
        _, ia, ib = np.intersect1d(_ns(ref[topic].stamp_s), _ns(bag[topic].stamp_s), return_indices=True)
        assert len(ia) >= len(ref[topic]) - 1  # the embedded bag's samples, but its last
        for name in ("position_m", "velocity_m_s"):
            assert np.abs(ref[topic][name][ia] - bag[topic][name][ib]).max() < 1e-9
    # The simulator's metrics see the controller's commands (cmd_vel) as the embedded runner's do.
    speeds = json.loads((embedded / "summary.json").read_text())["command_speed_m_s"]
    assert summary["samples"]["commands"] == 4 * len(bag["/uav1/cmd_vel"])
    np.testing.assert_allclose(
        summary["command_speed_m_s"]["max_per_vehicle"], speeds["max_per_vehicle"], rtol=1e-9
    )


def _recovered_episodes(kinds: list[str]) -> bool:
    """Fallback events that are whole episodes, each a timeout that recovered: timeout then
    resumed, or, for a node starved past the hold as well, timeout, hover, resumed."""
    k = 0
    while k < len(kinds):
        episode = kinds[k : k + 3] if kinds[k + 1 : k + 2] == ["hover"] else kinds[k : k + 2]
        if episode not in (["servo_timeout", "servo_resumed"], ["servo_timeout", "hover", "servo_resumed"]):
            return False
        k += len(episode)
    return True


def test_a_quadrotor_fleet_launched_passes_every_check(tmp_path):
    """paper_quadrotors.yaml on a 20 m line (its fleet, payload, cables, obstacles and gains; the
    figure-eight takes ~15 min of this machine in lockstep): `nsb-transport launch` flies the four
    X500s through the graph to the end of the path, every applicable check passes (exit 0), and
    the bag holds their four-motor commands."""
    data = yaml.safe_load((ROOT / "scenarios" / "paper_quadrotors.yaml").read_text())
    data["name"] = "paper_quadrotors_line"
    data["path"] = {"type": "line", "start": [60.0, 0.0, 8.0], "end": [60.0, 20.0, 8.0], "nu_max": 2.5}
    scenario = tmp_path / "paper_quadrotors_line.yaml"
    scenario.write_text(yaml.safe_dump(data))
    run_dir = tmp_path / "run"
    nsb = str(Path(sys.executable).parent / "nsb-transport")
    done = subprocess.run(
        [nsb, "launch", str(scenario), "--out", str(run_dir), "--compose-adaptation", "--no-plot"],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] and summary["error"] is None
    statuses = {name: check["status"] for name, check in summary["checks"].items()}
    assert statuses["path_completed"] == "passed" and "failed" not in statuses.values(), statuses
    bag = read_run(run_dir / "bag")
    for i in range(1, 5):
        servo = bag[f"/uav{i}/servo_cmd"]
        assert servo["command"].shape[1] == 4 and set(servo["kind"]) == {"quadrotor"}
        assert np.all((servo["command"] >= 0.0) & (servo["command"] <= 1.0))


def test_killed_adaptation_node_in_real_time_falls_back_and_the_run_ends_cleanly(tmp_path):
    run_dir = tmp_path / "rt"
    # A 0.3 s command timeout: the killed node is caught at once, while the live ones, late at
    # times on a loaded 2-core machine (p99 tens of ms), mostly stay clear of it.
    timeout_s = 0.3
    graph = _launch(
        run_dir,
        DOMAIN + 1,
        "realtime",
        4.0,
        sim_params={"fallback_hold_s": 0.5, "command_timeout_s": timeout_s},
        separate_recorder=True,  # the lockstep test has it in the simulator's process
    )
    try:
        deadline = time.monotonic() + 180.0  # a loaded 2-core machine took over 60 s
        while "graph up" not in graph.logs["/sim"].read_text():
            assert time.monotonic() < deadline and graph.processes["/sim"].poll() is None
            time.sleep(0.1)
        time.sleep(1.0)
        graph.processes["/uav2/adaptation"].send_signal(signal.SIGKILL)
        assert launch.supervise(graph, drain_s=0.5) == 0
    finally:
        codes = graph.stop()
    assert codes["/sim"] == 0 and codes["/recorder"] == 0
    summary = json.loads((run_dir / "summary.json").read_text())
    events = summary["graph"]["fallback_events"]
    # The killed node's vehicle falls back for good; a live node starved of the CPU for longer
    # than the timeout (seen on this 2-core machine) falls back too, and recovers.
    # Before the kill vehicle 2 may have been starved and recovered like the live ones.
    # The simulator's own fallback (an adaptation node's, v_c late, may show on a loaded machine).
    events = [e for e in events if e["node"] == "/sim"]
    killed = [e for e in events if e["vehicle"] == 2]
    kinds = [e["event"] for e in killed]
    assert kinds[-2:] == ["servo_timeout", "hover"]
    assert _recovered_episodes(kinds[:-2])
    killed = killed[-2:]
    for vehicle in (1, 3, 4):
        assert _recovered_episodes([e["event"] for e in events if e["vehicle"] == vehicle])
    # Engaged at the first period whose newest answered state was older than the timeout.
    assert timeout_s < killed[0]["silent_s"] < timeout_s + 0.0021  # within one 2 ms period
    assert summary["graph"]["state_to_servo_latency_ms"]["count"] > 0
    assert summary["error"] is None
    bag = read_run(run_dir / "bag")  # readable
    assert len(bag["/sim/events"]) == len(summary["graph"]["fallback_events"])
    killed_at = killed[0]["t_s"]
    # The other vehicles' commands go on to the end; vehicle 2's stop at the kill.
    assert bag["/uav1/servo_cmd"].stamp_s[-1] > killed_at + 1.0
    assert bag["/uav2/servo_cmd"].stamp_s[-1] < killed_at
    # Flown by the fallback, vehicle 2 stays near its place (hover, no divergence).
    pos = bag["/uav2/state_compact"]["position_m"]
    assert np.abs(pos[-1] - pos[0]).max() < 1.0
