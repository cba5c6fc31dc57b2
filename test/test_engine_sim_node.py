"""The sim node as a transport over the loop engine, in its own process: Ctrl-C mid-run (issue 13,
item 2) still leaves the whole summary, as the embedded runner's (the node used to publish after
rclpy had shut its context down, and lost the summary)."""

import json
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("nsb_transport_msgs.msg")

from nsb_ros import launch  # noqa: E402
from nsb_transport.bag import read_run  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "hover_unequal_load.yaml"
UP_TIMEOUT_S = 180.0  # start of a graph on a loaded 2-core machine [s]
RUNNING_BAG_BYTES = 200_000  # a bag this big holds ~1 s of the run (its chunks flush each second)


def _bag_bytes(run_dir: Path) -> int:
    return sum(f.stat().st_size for f in (run_dir / "bag").glob("*.mcap"))


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_ctrl_c_mid_run_leaves_the_whole_summary_and_a_readable_bag(tmp_path, mode):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    graph = launch.start_graph(SCENARIO, run_dir, mode=mode, duration_s=600.0, compose_adaptation=True)
    try:
        deadline = time.monotonic() + UP_TIMEOUT_S
        while "graph up" not in graph.logs["/sim"].read_text():
            assert time.monotonic() < deadline and graph.processes["/sim"].poll() is None
            time.sleep(0.1)
        while _bag_bytes(run_dir) < RUNNING_BAG_BYTES:  # the run is under way
            assert time.monotonic() < deadline and graph.processes["/sim"].poll() is None
            time.sleep(0.1)
        codes = graph.stop(["/sim"])  # SIGINT, as the launcher's Ctrl-C
    finally:
        graph.stop()
        graph.close()
    assert codes["/sim"] == 130, graph.logs["/sim"].read_text()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] is False and summary["error"] == "interrupted"
    assert 0.0 < summary["sim_time_s"] < 600.0 and summary["graph"]["mode"] == mode
    assert summary["checks"] and summary["scenario"] == "hover_unequal_load"
    states = read_run(run_dir / "bag")["/uav1/state_compact"]
    # Stamps are k periods summed in floating point: within a nanosecond of the summary's time.
    assert len(states) > 0 and states.stamp_s[-1] <= summary["sim_time_s"] + 1e-9
