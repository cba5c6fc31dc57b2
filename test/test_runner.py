"""The embedded runner and the CLI: a short scenario end to end, read back with the independent
`mcap` reader; determinism; Ctrl-C; bad input."""

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from nsb_transport.cli import main
from nsb_transport.commands import EXIT_BAD_INPUT, EXIT_INTERRUPTED

SCENARIO = """
name: short_line
duration: {duration}
vehicles:
  count: 4
formation:
  side: 4.0
rho: even
path:
  type: line
  start: [0.0, 0.0, 10.0]
  end: [40.0, 0.0, 12.0]
  nu_max: 2.0
obstacles:
  - box:
      center: [30.0, 15.0, 10.0]
      size: [4.0, 4.0, 20.0]
record:
  states_hz: 50
  viewer_hz: 10
  scans_hz: 10
  markers_hz: 2
"""


def _scenario(tmp_path: Path, duration: float, name: str = "short.yaml") -> Path:
    path = tmp_path / name
    path.write_text(SCENARIO.format(duration=duration))
    return path


def _mcap_messages(run_dir: Path) -> list:
    (mcap_file,) = (run_dir / "bag").glob("*.mcap")
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [
            (channel.topic, schema.name, message, decoded)
            for schema, channel, message, decoded in reader.iter_decoded_messages()
        ]


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    run_dir = tmp / "out"
    code = main(["run", str(_scenario(tmp, 4.0)), "--out", str(run_dir), "--quiet"])
    return code, run_dir


def test_run_leaves_bag_summary_and_figures(short_run):
    code, run_dir = short_run
    assert code in (0, 1)  # completed; a 4 s run may miss a check of the paper's result
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] is True
    assert summary["sim_time_s"] == pytest.approx(4.0, abs=0.003)
    assert (run_dir / "fig5_views.png").stat().st_size > 10_000
    assert (run_dir / "fig6_timeseries.png").stat().st_size > 10_000
    assert (run_dir / "scenario.yaml").read_text().startswith("\nname: short_line")


def test_bag_reads_back_with_the_independent_reader_at_the_scenario_rates(short_run):
    _, run_dir = short_run
    messages = _mcap_messages(run_dir)
    counts = Counter(topic for topic, *_ in messages)
    schemas = {topic: schema for topic, schema, *_ in messages}
    assert schemas["/uav1/state"] == "nav_msgs/msg/Odometry"
    assert schemas["/uav1/cmd_vel"] == "geometry_msgs/msg/TwistStamped"
    assert schemas["/uav1/cable_force"] == "geometry_msgs/msg/WrenchStamped"
    assert schemas["/uav1/lidar/points"] == "sensor_msgs/msg/PointCloud2"
    assert schemas["/markers"] == "visualization_msgs/msg/MarkerArray"
    assert schemas["/uav1/servo_cmd"] == "nsb_transport_msgs/msg/ActuatorCommand"
    # Rates over 4 s: states 50 Hz, viewer copies 10 Hz, controller 60 Hz, LiDAR 10 Hz.
    for i in range(1, 5):
        assert abs(counts[f"/uav{i}/state_compact"] - 200) <= 2
        assert abs(counts[f"/uav{i}/state"] - 40) <= 2
        assert abs(counts[f"/uav{i}/cmd_vel"] - 240) <= 2
        assert abs(counts[f"/uav{i}/lidar/points"] - 40) <= 2
    assert abs(counts["/controller/status"] - 240) <= 2
    # Values are physical: the payload hangs ~5.3 m under the vehicles and moves along +x.
    payload = [d for topic, _, _, d in messages if topic == "/payload/state"]
    vehicles = [d for topic, _, _, d in messages if topic == "/uav1/state_compact"]
    assert payload[-1].pose.pose.position.x > payload[0].pose.pose.position.x + 1.0
    depth = vehicles[-1].position.z - payload[-1].pose.pose.position.z
    assert 4.5 < depth < 6.0
    # The obstacle 15 m to the side is seen by the LiDAR.
    assert any(len(d.data) > 0 for topic, _, _, d in messages if topic == "/uav1/lidar/points")


def test_same_scenario_gives_the_same_numbers(short_run, tmp_path):
    _, run_dir = short_run
    again = tmp_path / "again"
    main(["run", str(_scenario(tmp_path, 4.0)), "--out", str(again), "--quiet", "--no-plot"])

    def payload_track(directory):
        return np.array(
            [[d.pose.pose.position.x, d.pose.pose.position.y, d.pose.pose.position.z]
             for topic, _, _, d in _mcap_messages(directory) if topic == "/payload/state"]
        )  # fmt: skip

    assert np.array_equal(payload_track(run_dir), payload_track(again))
    first = json.loads((run_dir / "summary.json").read_text())
    second = json.loads((again / "summary.json").read_text())
    assert first["path_error_m"] == second["path_error_m"]


def test_no_bag_writes_only_the_summary_with_the_same_metrics(short_run, tmp_path):
    """``run --no-bag``: no bag, no figures, and the same run (recording does not touch the loop)."""
    _, run_dir = short_run
    bare = tmp_path / "bare"
    code = main(["run", str(_scenario(tmp_path, 4.0)), "--out", str(bare), "--quiet", "--no-bag"])
    assert code in (0, 1)
    assert sorted(p.name for p in bare.iterdir()) == ["scenario.yaml", "summary.json"]
    first = json.loads((run_dir / "summary.json").read_text())
    second = json.loads((bare / "summary.json").read_text())
    assert second["complete"] is True
    assert second["sim_time_s"] == first["sim_time_s"]
    assert second["path_error_m"] == first["path_error_m"]
    assert second["checks"] == first["checks"]


def test_no_bag_with_live_is_refused(tmp_path, capsys):
    code = main(["run", str(_scenario(tmp_path, 1.0)), "--out", str(tmp_path / "x"), "--no-bag", "--live"])
    assert code == EXIT_BAD_INPUT
    assert not (tmp_path / "x").exists()
    assert "--no-bag" in capsys.readouterr().err


def test_info_and_plot_read_the_run_directory(short_run, capsys):
    _, run_dir = short_run
    assert main(["info", str(run_dir)]) == 0
    assert main(["plot", str(run_dir)]) == 0
    assert main(["plot", str(run_dir / "missing")]) == EXIT_BAD_INPUT


def test_bad_scenario_exits_2_with_one_line_naming_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(SCENARIO.format(duration=4.0).replace("nu_max: 2.0", "nu_max: fast"))
    assert main(["run", str(bad), "--out", str(tmp_path / "x"), "--quiet"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "path.nu_max" in err[0]
    assert not (tmp_path / "x").exists()


def test_unusable_run_directory_exits_2_with_one_line_and_keeps_the_file(tmp_path, capsys):
    scenario = str(_scenario(tmp_path, 1.0))
    a_file = tmp_path / "notes.txt"
    a_file.write_text("keep me")
    existing = tmp_path / "earlier"
    existing.mkdir()
    for out, extra, words in (
        (a_file, ["--overwrite"], "not a directory"),
        (existing, [], "--overwrite"),
        (a_file / "run", [], "cannot create"),
    ):
        assert main(["run", scenario, "--out", str(out), "--quiet", "--no-plot", *extra]) == EXIT_BAD_INPUT
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0] and str(out) in err[0]
    assert a_file.read_text() == "keep me" and existing.is_dir()


def test_ctrl_c_leaves_a_readable_bag_and_an_incomplete_summary(tmp_path):
    run_dir = tmp_path / "interrupted"
    env = dict(os.environ)
    # Long enough that it cannot end within the few seconds before the Ctrl-C (the runner does
    # ~25x real time here).
    duration_s = 1200.0
    scenario = str(_scenario(tmp_path, duration_s))
    command = [sys.executable, "-m", "nsb_transport.cli", "run", scenario, "--out", str(run_dir)]
    process = subprocess.Popen(
        [*command, "--quiet", "--no-plot"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 60.0
    while not (run_dir / "bag").exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(3.0)  # let it record for a while
    process.send_signal(signal.SIGINT)
    process.communicate(timeout=60)
    assert process.returncode == EXIT_INTERRUPTED
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] is False and summary["error"] == "interrupted"
    assert 0.0 < summary["sim_time_s"] < duration_s
    messages = _mcap_messages(run_dir)
    assert len([m for m in messages if m[0] == "/payload/state"]) > 10
    # Every sample up to the end is there once: states at 50 Hz, stamps increasing per topic.
    stamps: dict = {}
    for topic, _, message, _ in messages:
        stamps.setdefault(topic, []).append(message.log_time)
    for topic, values in stamps.items():
        assert np.all(np.diff(values) > 0), topic
    assert len(stamps["/payload/state"]) == pytest.approx(50.0 * summary["sim_time_s"], abs=2.0)


def test_runner_benchmark_reports_the_run_it_timed(tmp_path):
    from nsb_transport.bench import run_runner

    result = run_runner(_scenario(tmp_path, 2.0), cold=False)
    assert result.cache == "warm" and result.sim_s == pytest.approx(2.0, abs=0.002)
    # The loop alone is faster than loop + warm-up, and the command takes longer than either.
    assert result.loop_rtf >= result.rtf_with_compile > 0.0
    assert result.command_wall_s > result.sim_s / result.rtf_with_compile
    # The loop's CPU time is at most its wall time (one thread), and the command's takes more.
    assert result.loop_cpu_rtf >= result.loop_rtf * 0.99
    assert result.command_cpu_s > result.sim_s / result.loop_cpu_rtf
    assert result.bag_messages > 0


def test_runner_benchmark_without_the_bag_records_nothing(tmp_path):
    from nsb_transport.bench import run_runner

    result = run_runner(_scenario(tmp_path, 2.0), cold=False, bag=False)
    assert result.bag_messages == 0 and result.sim_s == pytest.approx(2.0, abs=0.002)


def _line_run(tmp_path: Path, name: str, wind_at_s: float | None) -> dict:
    """Summary of four helicopters carrying 9 kg on 9 m cables along a 25 m line, with an 8 m/s
    crosswind from ``wind_at_s`` (issue 9's sweep sample 85, shortened)."""
    from nsb_transport.runner import run_scenario
    from nsb_transport.scenario import load_scenario

    wind = f"wind: {{toward: [0, 1, 0], speed: 8.0, start: {wind_at_s}}}" if wind_at_s is not None else ""
    scenario = tmp_path / f"{name}.yaml"
    scenario.write_text(
        f"""
name: {name}
vehicles: {{count: 4}}
formation: {{side: 4.7}}
payload: {{mass: 9.0}}
cable: {{length: 9.0}}
path: {{type: line, start: [0, 0, 12], end: [25, 0, 12], nu_max: 1.6}}
{wind}
"""
    )
    run_scenario(load_scenario(scenario), tmp_path / name, plot=False, record=False)
    return json.loads((tmp_path / name / "summary.json").read_text())


def test_a_run_ends_when_the_payload_is_at_the_end_not_only_its_closest_point(tmp_path):
    """Wind rising as the payload arrives pushes it off the path beside the end point: its
    closest point is at the end, but it has not arrived. The run goes on until it is back."""
    calm = _line_run(tmp_path, "calm", None)
    arrival_s = calm["time_to_complete_s"]
    windy = _line_run(tmp_path, "windy", arrival_s - 3.0)
    assert windy["complete"]
    assert windy["path_error_m"]["max"] > 1.0  # knocked off
    assert windy["checks"]["path_completed"]["status"] == "passed"
    assert windy["path_end_distance_m"] < 0.75  # s and the path error both within 0.5 m
    assert windy["time_to_complete_s"] > arrival_s + 2.0
