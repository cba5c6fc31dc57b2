"""Issue 13, item 6: `nsb-transport replay RUN_DIR --check-controller` at the default recording
rates: a bag of `launch` holds every input the controller had (the simulator publishes every
period's state and every scan) and passes, and fails with a changed gain; an embedded bag at the
defaults (states at 50 Hz, the controller at 60 Hz) is refused with exit 2 instead of failing on
interpolated inputs. Real graph, real bags."""

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from nsb_ros.replay_check import InexactInputsError, check_controller  # noqa: E402
from nsb_transport.scenario import load_scenario  # noqa: E402

NSB = str(Path(sys.executable).parent / "nsb-transport")
# Three vehicles along a line past a pole: the scans reach the controller. Default record rates.
SCENARIO = """
name: check_at_default_rates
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
"""


def _nsb(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([NSB, *args], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("check") / "check.yaml"
    path.write_text(SCENARIO)
    return path


def test_a_graph_bag_at_the_default_rates_passes_and_a_changed_gain_fails(scenario_file, tmp_path):
    run_dir = tmp_path / "graph"
    launched = _nsb("launch", str(scenario_file), "--out", str(run_dir), "--compose-adaptation", "--no-plot")
    assert launched.returncode in (0, 1), launched.stderr  # checks may fail on a 2 s line
    same = check_controller(load_scenario(scenario_file), run_dir / "bag")
    assert same.v_c_recorded.shape[0] >= 119 and same.exact_inputs == same.v_c_recorded.shape[0]
    assert same.max_abs_diff < 1e-6
    assert _nsb("replay", str(run_dir), "--check-controller").returncode == 0

    changed = tmp_path / "changed.yaml"
    changed.write_text(SCENARIO + "controller:\n  formation_gain_m_s: 2.0\n")
    assert check_controller(load_scenario(changed), run_dir / "bag").max_abs_diff > 1e-2
    assert _nsb("replay", str(run_dir), "--check-controller", "--scenario", str(changed)).returncode == 1


def test_an_embedded_bag_at_the_default_rates_is_refused(scenario_file, tmp_path):
    run_dir = tmp_path / "embedded"
    assert _nsb("run", str(scenario_file), "--out", str(run_dir), "--quiet", "--no-plot").returncode in (0, 1)
    with pytest.raises(InexactInputsError, match="record.states_hz"):
        check_controller(load_scenario(scenario_file), run_dir / "bag")
    refused = _nsb("replay", str(run_dir), "--check-controller")
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
