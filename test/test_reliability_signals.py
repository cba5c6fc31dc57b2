"""Issue 13, item 6: Ctrl-C (SIGINT) and SIGTERM in every phase of `nsb-transport run` (set-up,
run, figures) and of `launch` (set-up, drain, figures; the run phase: test_reliability_launch.py) exit
130 with no traceback and leave nothing (set-up) or a consistent run directory: a summary.json
that parses, a sound bag, no half-drawn figure; the sim node keeps its summary under repeated
SIGINTs. Each phase is found by what the run leaves on disk: scenario.yaml (set-up starts), the
bag's first chunk (the loop runs), summary.json (the figures, or the launcher's drain, are
next), summary.json with the recorder's counts merged (the launcher's figures are next), the
simulator's "graph up" log line."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from nsb_transport.bag.check import check_bag

ROOT = Path(__file__).resolve().parents[1]
NSB = str(Path(sys.executable).parent / "nsb-transport")
HOVER = ROOT / "scenarios" / "hover_unequal_load.yaml"
PHASE_TIMEOUT_S = 300.0  # a loaded 2-core machine [s]


def _scenario(tmp_path: Path, duration_s: float) -> Path:
    text = yaml.safe_load(HOVER.read_text())
    text["duration"] = duration_s
    path = tmp_path / "hover.yaml"
    path.write_text(yaml.safe_dump(text))
    return path


def _marker(run_dir: Path, phase: str) -> bool:
    if phase == "set-up":
        return (run_dir / "scenario.yaml").exists()
    if phase == "run":  # the bag's first chunk (~1.6 s of sim time) is on disk
        return any(f.stat().st_size > 4096 for f in (run_dir / "bag").glob("*.mcap"))
    return (run_dir / "summary.json").exists()


def _interrupt_in(tmp_path: Path, phase: str, sig: signal.Signals) -> tuple[int, str, Path]:
    run_dir = tmp_path / "run"
    # 8 s of hover: set-up ~1-3 s, the loop several seconds, the figures a few more.
    run = subprocess.Popen(
        [NSB, "run", str(_scenario(tmp_path, 8.0)), "--out", str(run_dir), "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + PHASE_TIMEOUT_S
        while not _marker(run_dir, phase):
            assert run.poll() is None, run.stderr.read()
            assert time.monotonic() < deadline
            time.sleep(0.005)
        run.send_signal(sig)
        _, stderr = run.communicate(timeout=PHASE_TIMEOUT_S)
    finally:
        run.kill()
        run.wait()
    return run.returncode, stderr, run_dir


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("phase", ["set-up", "run", "figures"])
def test_an_interrupt_in_any_phase_exits_130_and_leaves_a_consistent_run_dir(tmp_path, phase, sig):
    status, stderr, run_dir = _interrupt_in(tmp_path, phase, sig)
    assert status == 130
    assert "Traceback" not in stderr
    if phase == "set-up":
        assert not run_dir.exists()
        return
    summary = json.loads((run_dir / "summary.json").read_text())
    assert check_bag(run_dir / "bag").damage == []
    assert not (run_dir / ".disk_reserve").exists()
    if phase == "run":
        assert summary["complete"] is False and summary["error"] == "interrupted"
        assert 0.0 < summary["sim_time_s"] < 8.0
    else:  # the run was whole; the figures are left out, none half drawn
        assert summary["complete"] is True and summary["sim_time_s"] == pytest.approx(8.0, abs=0.01)
        assert not list(run_dir.glob("*.png"))


def _launch_until(tmp_path: Path, marker, duration_s: float) -> tuple[subprocess.Popen, Path]:
    """`nsb-transport launch` (composed adaptation) of the hover, left running once
    ``marker(run_dir)`` holds."""
    run_dir = tmp_path / "graph"
    launcher = subprocess.Popen(
        [NSB, "launch", str(_scenario(tmp_path, duration_s)), "--out", str(run_dir), "--compose-adaptation"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + PHASE_TIMEOUT_S
    while not marker(run_dir):
        if launcher.poll() is not None or time.monotonic() > deadline:
            launcher.kill()
            pytest.fail(f"the launch ended or hung before its phase: {launcher.communicate()[1]}")
        time.sleep(0.005)
    return launcher, run_dir


def _graph_up(run_dir: Path) -> bool:
    log = run_dir / "logs" / "sim.log"
    return log.exists() and "graph up" in log.read_text()


def _finish(launcher: subprocess.Popen) -> tuple[int, str]:
    try:
        _, stderr = launcher.communicate(timeout=PHASE_TIMEOUT_S)
    finally:
        launcher.kill()
        launcher.wait()
    return launcher.returncode, stderr


def test_sigterm_while_the_graph_sets_up_exits_130_and_leaves_nothing(tmp_path):
    # Set-up: every node started (processes.json lists the simulator), the graph not up yet.
    def setting_up(run_dir: Path) -> bool:
        processes = run_dir / "logs" / "processes.json"
        return processes.exists() and "/sim" in processes.read_text() and not _graph_up(run_dir)

    launcher, run_dir = _launch_until(tmp_path, setting_up, 4.0)
    pids = json.loads((run_dir / "logs" / "processes.json").read_text()).values()
    launcher.send_signal(signal.SIGTERM)
    status, stderr = _finish(launcher)
    assert status == 130 and "Traceback" not in stderr
    assert not run_dir.exists()
    assert not [pid for pid in pids if Path(f"/proc/{pid}").exists()]


def test_ctrl_c_while_the_launcher_drains_exits_130_and_leaves_the_whole_run(tmp_path):
    # Drain: the simulator has written summary.json and ended; the launcher still waits for the
    # recorder's last messages, then merges the counts and draws the figures.
    launcher, run_dir = _launch_until(tmp_path, lambda d: (d / "summary.json").exists(), 3.0)
    launcher.send_signal(signal.SIGINT)
    status, stderr = _finish(launcher)
    assert status == 130 and "Traceback" not in stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] is True and summary["sim_time_s"] == pytest.approx(3.0, abs=0.01)
    assert check_bag(run_dir / "bag").damage == []
    assert not list(run_dir.glob("*.png"))


def test_the_sim_node_keeps_its_summary_under_repeated_ctrl_c(tmp_path):
    """SIGINT after SIGINT to the simulator (every 2 ms until it exits): the first ends the run,
    the others fall while it writes its summary, which is whole all the same."""
    launcher, run_dir = _launch_until(tmp_path, lambda d: _marker(d, "run"), 600.0)  # recording
    try:
        sim = json.loads((run_dir / "logs" / "processes.json").read_text())["/sim"]
        sent = 0
        while Path(f"/proc/{sim}").exists() and "Z" not in Path(f"/proc/{sim}/stat").read_text().split()[2]:
            os.kill(sim, signal.SIGINT)
            sent += 1
            time.sleep(0.002)
    except (ProcessLookupError, FileNotFoundError):
        pass
    finally:
        status, stderr = _finish(launcher)
    assert sent > 1
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] is False and summary["error"] == "interrupted"
    assert 0.0 <= summary["sim_time_s"] < 600.0 and summary["graph"]["mode"] == "lockstep"
    assert summary["n_vehicles"] == 4 and "checks" in summary and "rates_hz" in summary
    assert status == 130 and "Traceback" not in stderr


def _counts_merged(run_dir: Path) -> bool:
    """The launcher has merged the recorder's counts into summary.json: its figures come next."""
    try:
        return bool(json.loads((run_dir / "summary.json").read_text()).get("message_counts"))
    except (OSError, ValueError):  # not written yet, or being replaced
        return False


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_while_the_launcher_draws_the_figures_exits_130_and_leaves_the_whole_run(tmp_path, sig):
    launcher, run_dir = _launch_until(tmp_path, _counts_merged, 3.0)
    launcher.send_signal(sig)
    status, stderr = _finish(launcher)
    assert status == 130 and "Traceback" not in stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] is True and summary["sim_time_s"] == pytest.approx(3.0, abs=0.01)
    assert sum(summary["message_counts"].values()) > 0
    assert check_bag(run_dir / "bag").damage == []
    assert not list(run_dir.glob("*.png"))  # none half drawn: `plot` draws them
