"""Issue 13, faults: a disk that fills during a run (a real small tmpfs, mounted in a private
mount namespace with `unshare -rm`) and an output directory without permissions end `run` and
`launch` with one line and exit 1 (2 before the run), no traceback; the run directory keeps a
summary.json and a bag that is closed (or that `nsb-transport recover` closes, rebuilding a
missing summary.json too). Real processes, real DDS, bags read back with the `mcap` library."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader

from nsb_transport.bag.check import RECOVERED_KEY, check_bag, mcap_file
from nsb_transport.faults import is_fault

ROOT = Path(__file__).resolve().parents[1]
NSB = str(Path(sys.executable).parent / "nsb-transport")
HOVER = ROOT / "scenarios" / "hover_unequal_load.yaml"


def _tmpfs_allowed() -> bool:
    try:
        probe = subprocess.run(
            ["unshare", "-rm", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"],
            capture_output=True,
            timeout=30,
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return probe.returncode == 0


needs_tmpfs = pytest.mark.skipif(not _tmpfs_allowed(), reason="cannot mount a tmpfs (unshare -rm)")


def _scenario(tmp_path: Path, duration_s: float) -> Path:
    """The four-vehicle hover for ``duration_s`` [s]."""
    text = yaml.safe_load(HOVER.read_text())
    text["duration"] = duration_s
    path = tmp_path / f"hover_{duration_s:g}s.yaml"
    path.write_text(yaml.safe_dump(text))
    return path


def _on_full_tmpfs(tmp_path: Path, size_kb: int, *args: str) -> tuple[int, str, Path]:
    """`nsb-transport ARGS --out MNT/run` on a fresh tmpfs of ``size_kb`` KiB mounted at MNT;
    the exit status, stderr, and a copy of the run directory made before the tmpfs goes."""
    mnt, keep = tmp_path / "mnt", tmp_path / "kept"
    mnt.mkdir()
    keep.mkdir()
    err = tmp_path / "stderr"
    command = " ".join([NSB, *args, "--out", str(mnt / "run"), f"2>{err}"])
    script = (
        f"mount -t tmpfs -o size={size_kb}k tmpfs {mnt} || exit 99; nice -n 5 {command}; status=$?; "
        f"cp -a {mnt}/run {keep}/; exit $status"
    )
    done = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, timeout=900)
    assert done.returncode != 99, done.stderr
    return done.returncode, err.read_text(), keep / "run"


def _read_mcap(bag_dir: Path) -> dict[str, list[int]]:
    """Log times [ns] of every message of the bag's MCAP file per topic (the `mcap` reader)."""
    stamps: dict[str, list[int]] = {}
    with open(mcap_file(bag_dir), "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            stamps.setdefault(channel.topic, []).append(message.log_time)
    return stamps


def _metadata_counts(bag_dir: Path) -> dict[str, int]:
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}


def _assert_one_line(stderr: str, launcher: bool = False) -> None:
    lines = [line for line in stderr.splitlines() if line.strip()]
    if launcher:  # its first line says where the graph runs
        lines = [line for line in lines if "processes on ROS domain" not in line]
    assert "Traceback" not in stderr
    assert len(lines) == 1, stderr


def _assert_stopped_and_closed(run_dir: Path, duration_s: float) -> dict:
    """The run stopped early with a write fault in summary.json, and its bag is closed, sound and
    holds, per topic, what its metadata counts, up to the summary's sim time."""
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] is False and is_fault(summary["error"])
    assert 0.0 < summary["sim_time_s"] < duration_s
    bag_dir = run_dir / "bag"
    check = check_bag(bag_dir)
    assert check.damage == [] and check.chunks >= 1
    assert check.crc_checked == check.chunks
    stamps = _read_mcap(bag_dir)
    assert {topic: len(s) for topic, s in stamps.items()} == _metadata_counts(bag_dir)
    assert len(stamps["/clock"]) > 10
    assert max(stamps["/clock"]) <= summary["sim_time_s"] * 1e9 + 1
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert RECOVERED_KEY in meta["custom_data"]
    assert not (run_dir / ".disk_reserve").exists()
    return summary


@needs_tmpfs
def test_run_on_a_disk_that_fills_closes_the_bag_and_writes_the_summary(tmp_path):
    # 1.6 MB: the run's 1 MiB reserve, then ~0.55 MB of bag (about 5 of the run's 8 s); once
    # the disk is full the reserve holds the summary and the rebuilt bag.
    status, stderr, run_dir = _on_full_tmpfs(tmp_path, 1600, "run", str(_scenario(tmp_path, 8.0)), "--quiet")
    assert status == 1
    _assert_one_line(stderr)
    _assert_stopped_and_closed(run_dir, 8.0)
    assert not list(run_dir.glob("*.png"))


@needs_tmpfs
def test_launch_on_a_disk_that_fills_closes_the_bag_and_writes_the_summary(tmp_path):
    status, stderr, run_dir = _on_full_tmpfs(
        tmp_path, 1600, "launch", str(_scenario(tmp_path, 8.0)), "--compose-adaptation"
    )
    assert status == 1
    _assert_one_line(stderr, launcher=True)
    summary = _assert_stopped_and_closed(run_dir, 8.0)
    assert summary["graph"]["mode"] == "lockstep"


@needs_tmpfs
def test_a_bag_the_full_disk_cannot_close_is_recovered_with_its_summary(tmp_path):
    # 2.2 MB: ~1.2 MB of bag when the disk fills; the freed reserve holds the summary but not a
    # rebuilt copy of the bag: it stays open, `info` says what is damaged, `recover` closes it.
    status, stderr, run_dir = _on_full_tmpfs(tmp_path, 2200, "run", str(_scenario(tmp_path, 16.0)), "--quiet")
    assert status == 1
    _assert_one_line(stderr)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["complete"] is False and is_fault(summary["error"])
    damage = check_bag(run_dir / "bag").damage
    assert any("metadata.yaml is missing" in d for d in damage)
    info = subprocess.run([NSB, "info", str(run_dir)], capture_output=True, text=True, timeout=120)
    assert info.returncode == 1 and "Traceback" not in info.stderr

    (run_dir / "summary.json").unlink()  # as if the process had died before writing it
    recovered = subprocess.run([NSB, "recover", str(run_dir)], capture_output=True, text=True, timeout=300)
    assert recovered.returncode == 0, recovered.stderr
    assert check_bag(run_dir / "bag").damage == []
    stamps = _read_mcap(run_dir / "bag")
    assert {topic: len(s) for topic, s in stamps.items()} == _metadata_counts(run_dir / "bag")
    rebuilt = json.loads((run_dir / "summary.json").read_text())
    assert rebuilt["complete"] is False and rebuilt["n_vehicles"] == 4
    assert rebuilt["sim_time_s"] == pytest.approx(max(max(s) for s in stamps.values()) / 1e9)
    assert rebuilt["message_counts"] == _metadata_counts(run_dir / "bag")
    for command in ("info", "plot"):
        done = subprocess.run([NSB, command, str(run_dir)], capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in run_dir.glob("*.png")) == ["fig5_views.png", "fig6_timeseries.png"]


def _without_permission_override() -> list[str]:
    """A command prefix that takes root's permission override away (chmod then binds it)."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: permissions do not bind")
    return ["setpriv", "--bounding-set=-dac_override,-dac_read_search"]


@pytest.mark.parametrize("command", ["run", "launch"])
def test_an_output_directory_without_permissions_is_one_line_and_exit_2(tmp_path, command):
    locked = tmp_path / "locked"
    locked.mkdir()
    scenario = str(_scenario(tmp_path, 1.0))
    locked.chmod(0)
    try:
        for out, extra in ((locked / "run", []), (locked, ["--overwrite"])):
            done = subprocess.run(
                [*_without_permission_override(), NSB, command, scenario, "--out", str(out), *extra],
                capture_output=True,
                text=True,
                timeout=300,
            )
            assert done.returncode == 2, done.stderr
            _assert_one_line(done.stderr)
    finally:
        locked.chmod(0o755)
    assert list(locked.iterdir()) == []
