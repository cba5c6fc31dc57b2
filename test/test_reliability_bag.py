"""Issue 13, bags: chunk CRCs written and checked, `info` naming what is damaged, and
`nsb-transport recover` rebuilding the bag of a simulator killed with -9 mid-run (a real graph)."""

import json
import shutil
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from nsb_transport.bag import BagError, CorruptBagError, RunBagWriter, read_run
from nsb_transport.bag.check import check_bag, mcap_file

ROOT = Path(__file__).resolve().parents[1]
NSB = str(Path(sys.executable).parent / "nsb-transport")
CHUNK_OP, MESSAGE_OP = 0x06, 0x05


def _nsb(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([NSB, *args], capture_output=True, text=True, timeout=300)


def _write_bag(bag_dir: Path, compression: str, seconds: float = 6.0) -> None:
    rng = np.random.default_rng(3)
    with RunBagWriter(bag_dir, 2, compression=compression) as writer:
        for t in np.arange(0.0, seconds, 0.002):
            writer.write_clock(t)
            writer.write_cmd_vels(t, rng.normal(size=(2, 4)))


def _chunks(data: bytes) -> list[tuple[int, int, bytes]]:
    """(offset, stored CRC, uncompressed records) of every whole chunk of an MCAP file."""
    from backports import zstd

    out, at = [], 8
    while at + 9 <= len(data):
        op, size = struct.unpack_from("<BQ", data, at)
        if at + 9 + size > len(data):
            break  # a record the writer did not finish
        if op == CHUNK_OP:
            _, _, raw_size, crc, n = struct.unpack_from("<QQQII", data, at + 9)
            compression = data[at + 41 : at + 41 + n].decode()
            (length,) = struct.unpack_from("<Q", data, at + 41 + n)
            body = data[at + 49 + n : at + 49 + n + length]
            out.append((at, crc, zstd.decompress(body) if compression else body))
        at += 9 + size
    return out


def _messages(records: bytes) -> int:
    """Message records among a chunk's records."""
    count, at = 0, 0
    while at < len(records):
        op, size = struct.unpack_from("<BQ", records, at)
        count += op == MESSAGE_OP
        at += 9 + size
    return count


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_chunks_carry_their_crc_and_a_changed_byte_is_caught(tmp_path, compression):
    bag = tmp_path / "bag"
    _write_bag(bag, compression)
    data = mcap_file(bag).read_bytes()
    chunks = _chunks(data)
    assert len(chunks) >= 1
    assert all(crc != 0 and crc == zlib.crc32(records) for _, crc, records in chunks)
    check = check_bag(bag)
    assert check.damage == [] and check.crc_checked == check.chunks == len(chunks)

    offset = chunks[0][0]
    damaged = bytearray(data)
    damaged[offset + 4096] ^= 0x10  # a bit of a message inside the first chunk
    mcap_file(bag).write_bytes(bytes(damaged))
    (problem,) = check_bag(bag).damage
    assert problem.startswith(f"chunk 1 at byte {offset} (messages 0.000..")
    assert "CRC mismatch" in problem or "cannot be decompressed" in problem
    with pytest.raises(CorruptBagError, match=f"chunk 1 at byte {offset}"):
        read_run(bag)


def test_info_says_what_is_damaged(tmp_path):
    run_dir = tmp_path / "run"
    _write_bag(run_dir / "bag", "zstd", seconds=2.0)
    (run_dir / "summary.json").write_text(json.dumps({"scenario": "s", "complete": True}))
    done = _nsb("info", str(run_dir))
    assert done.returncode == 0 and "  sound: 1 chunks, 1 of them with a matching CRC" in done.stdout

    meta = yaml.safe_load((run_dir / "bag" / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["message_count"] += 5
    (run_dir / "bag" / "metadata.yaml").write_text(yaml.safe_dump(meta))
    done = _nsb("info", str(run_dir))
    assert done.returncode == 1
    assert f"bag: {run_dir / 'bag'} is DAMAGED" in done.stdout
    assert "metadata.yaml counts 3005 messages, the chunks index 3000" in done.stdout

    data = mcap_file(run_dir / "bag").read_bytes()
    mcap_file(run_dir / "bag").write_bytes(data[: len(data) - 200])  # summary and footer cut off
    done = _nsb("info", str(run_dir))
    assert done.returncode == 1 and "no summary, index or footer" in done.stdout
    assert f"`nsb-transport recover {run_dir}`" in done.stdout


def _wait_periods(run_dir: Path, launcher: subprocess.Popen, flushed_bytes: int) -> None:
    """Wait until the graph runs and the recorder has flushed ``flushed_bytes`` of chunks."""
    deadline = time.monotonic() + 180.0
    while True:
        assert launcher.poll() is None and time.monotonic() < deadline
        files = list((run_dir / "bag").glob("*.mcap")) if (run_dir / "bag").is_dir() else []
        if files and files[0].stat().st_size > flushed_bytes:
            return
        time.sleep(0.2)


def test_recover_rebuilds_the_bag_of_a_simulator_killed_with_9(tmp_path):
    pytest.importorskip("rclpy")
    pytest.importorskip("nsb_transport_msgs.msg")
    run_dir = tmp_path / "run"
    launcher = subprocess.Popen(
        [NSB, "launch", str(ROOT / "scenarios" / "hover_unequal_load.yaml"), "--out", str(run_dir)]
        + ["--compose-adaptation", "--no-plot", "--duration", "600"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_periods(run_dir, launcher, 200_000)
        sim = json.loads((run_dir / "logs" / "processes.json").read_text())["/sim"]
        subprocess.run(["kill", "-9", str(sim)], check=True)
        _, err = launcher.communicate(timeout=120)
    finally:
        launcher.kill()
        launcher.wait()
    assert launcher.returncode == 1
    assert f"node /sim (pid {sim}) was killed by SIGKILL" in err
    assert f"`nsb-transport recover {run_dir}` rebuilds" in err

    with pytest.raises(BagError, match="recover"):
        read_run(run_dir / "bag")
    info = _nsb("info", str(run_dir))
    assert info.returncode == 1 and "metadata.yaml is missing" in info.stdout, info.stdout + info.stderr
    kept = tmp_path / "killed-bag"
    shutil.copytree(run_dir / "bag", kept)

    done = _nsb("recover", str(run_dir))
    assert done.returncode == 0, done.stderr
    assert "index and metadata.yaml rebuilt" in done.stdout
    assert check_bag(run_dir / "bag").damage == []
    bag = read_run(run_dir / "bag")
    assert not bag.complete and bag.n_vehicles == 4
    # Every message of the whole chunks is back: each vehicle's periods from the start, none
    # missing. The recorder drains its subscriptions in any order, so where the kill cut the
    # chunks one vehicle's states may end a few periods before another's (3 seen).
    starts = set()
    for i in range(1, 5):
        stamps = np.round(bag[f"/uav{i}/state_compact"].stamp_s * 1e9).astype(np.int64)
        assert len(stamps) > 100
        assert np.all(np.diff(stamps) == 2_000_000)
        starts.add(int(stamps[0]))
    assert len(starts) == 1
    meta = yaml.safe_load((run_dir / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == sum(len(series) for series in bag.values())
    # Every message the killed writer had put in a whole chunk is back.
    assert meta["message_count"] == sum(
        _messages(records) for _, _, records in _chunks(mcap_file(kept).read_bytes())
    )
    assert _nsb("info", str(run_dir)).returncode == 0
    assert _nsb("recover", str(run_dir)).stdout.endswith("is sound; nothing to recover\n")
