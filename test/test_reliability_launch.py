"""Issue 13: the launcher owns its graph (signals, a killed launcher, exit status as `run`'s), two
launches on one machine keep apart (domain ids), DDS listens on loopback only, and a node killed
with -9 is reported with its Fast DDS files removed. Real `nsb-transport launch` processes, real
DDS, real signals."""

import dataclasses
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("nsb_transport_msgs.msg")

from nsb_ros import isolation, lockstep  # noqa: E402
from nsb_ros.launch import PROFILE_NAME  # noqa: E402
from nsb_ros.node_main import ORPHAN_GRACE_S  # noqa: E402
from nsb_transport.bag import read_run  # noqa: E402
from nsb_transport.bag.check import check_bag as check_bag  # noqa: E402
from nsb_transport.runner import run_scenario  # noqa: E402
from nsb_transport.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NSB = str(Path(sys.executable).parent / "nsb-transport")
HOVER = ROOT / "scenarios" / "hover_unequal_load.yaml"
UP_TIMEOUT_S = 180.0  # start of a graph on a loaded 2-core machine (imports, numba cache) [s]


def _launch(run_dir: Path, *args: str, scenario: Path = HOVER) -> subprocess.Popen:
    """`nsb-transport launch` with composed adaptation nodes, its stderr in RUN_DIR.stderr."""
    err = open(run_dir.with_suffix(".stderr"), "w")  # noqa: SIM115 (the child keeps it)
    return subprocess.Popen(
        [NSB, "launch", str(scenario), "--out", str(run_dir), "--compose-adaptation", "--no-plot", *args],
        stdout=subprocess.PIPE,
        stderr=err,
        text=True,
    )


def _stderr(run_dir: Path) -> str:
    return run_dir.with_suffix(".stderr").read_text()


def _wait_graph_up(run_dir: Path, launcher: subprocess.Popen) -> dict[str, int]:
    """Wait until the simulator has seen every node; the pids of the graph's processes."""
    deadline = time.monotonic() + UP_TIMEOUT_S
    log = run_dir / "logs" / "sim.log"
    while not (log.exists() and "graph up" in log.read_text()):
        assert launcher.poll() is None, _stderr(run_dir)
        assert time.monotonic() < deadline, "the graph did not come up"
        time.sleep(0.2)
    return json.loads((run_dir / "logs" / "processes.json").read_text())


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _address(hex_address: str) -> str:
    """An address of /proc/net/{udp,tcp}{,6} in dotted or colon form."""
    raw = bytes.fromhex(hex_address)
    if len(raw) == 4:
        return ".".join(str(b) for b in raw[::-1])
    words = [raw[k : k + 4][::-1] for k in range(0, 16, 4)]  # four host-order 32-bit words
    return ":".join(b"".join(words)[k : k + 2].hex() for k in range(0, 16, 2))


def _bound_addresses(pid: int) -> set[str]:
    """Local addresses of the sockets of process ``pid`` bound to a port (UDP and TCP, v4/v6)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    addresses = set()
    for proto in ("udp", "udp6", "tcp", "tcp6"):
        for line in Path(f"/proc/{pid}/net/{proto}").read_text().splitlines()[1:]:
            fields = line.split()
            address, port = fields[1].rsplit(":", 1)
            if fields[9] in inodes and int(port, 16):
                addresses.add(_address(address))
    return addresses


def _loopback(address: str) -> bool:
    return address.startswith("127.") or address == "0000:0000:0000:0000:0000:0000:0000:0001"


def _domain(run_dir: Path) -> int:
    return int(re.search(r"on ROS domain (\d+)", _stderr(run_dir)).group(1))


def _assert_released(domain: int, launcher_pid: int, timeout_s: float = 10.0) -> None:
    """The launch of ``launcher_pid`` lets go of ``domain`` within ``timeout_s`` [s] (a node's
    descriptors close as its last thread ends, which can trail its main thread's exit; another
    launch on this shared machine may take the domain since)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            isolation.acquire_domain(domain).release()
            return
        except isolation.DomainBusyError as exc:
            if f"(pid {launcher_pid})" not in str(exc):
                return
            assert time.monotonic() < deadline, exc
        time.sleep(0.2)


@pytest.mark.parametrize(
    ("sig", "network"), [(signal.SIGINT, False), (signal.SIGTERM, False), (signal.SIGHUP, True)]
)
def test_a_stop_signal_ends_every_node_and_exits_130(tmp_path, sig, network):
    """Also: the graph binds loopback addresses only, or with --network other ones too."""
    run_dir = tmp_path / "run"
    launcher = _launch(run_dir, "--duration", "600", *(["--network"] if network else []))
    try:
        pids = _wait_graph_up(run_dir, launcher)
        assert set(pids) == {"/controller", "/adaptation", "/sim"}
        addresses = set().union(*(_bound_addresses(pid) for pid in pids.values()))
        assert addresses
        assert (run_dir / PROFILE_NAME).is_file() != network
        if network:
            assert not all(_loopback(a) for a in addresses), addresses
        else:
            assert all(_loopback(a) for a in addresses), addresses
        launcher.send_signal(sig)
        launcher.communicate(timeout=60)
    finally:
        launcher.kill()
        launcher.wait()
    assert launcher.returncode == 130, _stderr(run_dir)
    assert not [name for name, pid in pids.items() if _alive(pid)]
    assert json.loads((run_dir / "summary.json").read_text())["complete"] is False
    assert check_bag(run_dir / "bag").damage == []  # closed: index, summary, metadata.yaml
    _assert_released(_domain(run_dir), launcher.pid)


def test_the_nodes_end_when_the_launcher_is_killed(tmp_path):
    run_dir = tmp_path / "run"
    launcher = _launch(run_dir, "--duration", "600")
    try:
        pids = _wait_graph_up(run_dir, launcher)
    finally:
        launcher.kill()
        launcher.wait()
    killed = time.monotonic()
    while any(_alive(pid) for pid in pids.values()):
        assert time.monotonic() - killed < ORPHAN_GRACE_S + 5.0, [n for n, p in pids.items() if _alive(p)]
        time.sleep(0.1)
    # They ended as on Ctrl-C: the summary written once (one SIGINT however many threads the
    # kernel signals), the bag closed.
    assert json.loads((run_dir / "summary.json").read_text())["complete"] is False
    assert check_bag(run_dir / "bag").damage == []
    # The nodes held the domain's lock; with the last of them gone it is free.
    _assert_released(_domain(run_dir), launcher.pid)


def _scenario(tmp_path: Path, source: str, duration_s: float) -> Path:
    text = (ROOT / "scenarios" / source).read_text()
    text, n = re.subn(r"(?m)^duration: .*$", f"duration: {duration_s}", text)
    assert n == 1
    path = tmp_path / source
    path.write_text(text)
    return path


@pytest.mark.parametrize(("source", "expected"), [("hover_unequal_load.yaml", 0), ("line_with_wind.yaml", 1)])
def test_launch_exits_as_run_does(tmp_path, source, expected):
    """0 every applicable check passed; 1 a check failed (0.6 s of a 150 m line: not completed)."""
    scenario = _scenario(tmp_path, source, 0.6)
    embedded = subprocess.run(
        [NSB, "run", str(scenario), "--out", str(tmp_path / "embedded"), "--no-plot", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    launcher = _launch(tmp_path / "graph", scenario=scenario)
    launcher.communicate(timeout=300)
    assert embedded.returncode == launcher.returncode == expected, (
        embedded.stderr,
        _stderr(tmp_path / "graph"),
    )


def test_two_launches_at_once_keep_apart(tmp_path):
    """A second launch on a busy domain is refused and leaves nothing; two launches on their own
    domains, run at once, each record exactly one run's messages, equal to the embedded runner."""
    duration = 0.6
    first = _launch(tmp_path / "a", "--duration", str(duration))
    try:
        deadline = time.monotonic() + UP_TIMEOUT_S
        while "on ROS domain" not in _stderr(tmp_path / "a"):
            assert first.poll() is None and time.monotonic() < deadline, _stderr(tmp_path / "a")
            time.sleep(0.1)
        domain = _domain(tmp_path / "a")
        refused = subprocess.run(
            [NSB, "launch", str(HOVER), "--out", str(tmp_path / "refused"), "--domain-id", str(domain)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert refused.returncode == 2
        assert (
            f"ROS domain {domain} is in use: another nsb-transport launch (pid {first.pid})" in refused.stderr
        )
        assert not (tmp_path / "refused").exists()
        second = _launch(tmp_path / "b", "--duration", str(duration))
        second.communicate(timeout=300)
        first.communicate(timeout=300)
    finally:
        first.kill()
        first.wait()
    assert first.returncode == second.returncode == 0, (_stderr(tmp_path / "a"), _stderr(tmp_path / "b"))
    assert _domain(tmp_path / "b") != domain

    sc = load_scenario(HOVER)
    embedded = tmp_path / "embedded"
    run_scenario(
        dataclasses.replace(sc, duration_s=duration), embedded, plot=False, progress_stream=io.StringIO()
    )
    ref = read_run(embedded / "bag")
    periods = round(duration / 0.002)
    for name in ("a", "b"):
        bag = read_run(tmp_path / name / "bag")
        for i in range(1, 5):
            # Another run's commands would show as extra messages (issue 13: 7,629 instead of 4,000).
            # One state per period and the one the run ended in; one answer per period.
            assert len(bag[f"/uav{i}/state_compact"]) == periods + 1
            assert len(bag[f"/uav{i}/servo_cmd"]) == periods
            assert len(bag[f"/uav{i}/cmd_vel"]) == int(np.ceil(duration * 60 - 1e-9))
        for topic in ["/payload/state"] + [f"/uav{i}/state_compact" for i in range(1, 5)]:
            stamps = np.round(bag[topic].stamp_s * 1e9).astype(np.int64)
            ref_stamps = np.round(ref[topic].stamp_s * 1e9).astype(np.int64)
            _, ia, ib = np.intersect1d(ref_stamps, stamps, return_indices=True)
            assert len(ia) >= len(ref[topic]) - 1
            assert np.abs(ref[topic]["position_m"][ia] - bag[topic]["position_m"][ib]).max() < 1e-9


# `nsb-transport launch` with both of its domain checks off: the lock file in a directory of its
# own (NSB_TRANSPORT_DOMAIN_LOCK_DIR) and the bound-ports check, which would refuse the domain of
# the running first launch. The rest is the launcher as it is.
_UNGUARDED_LAUNCH = (
    "import sys; from nsb_ros import isolation; isolation.bound_udp_ports = set;"
    " from nsb_transport.cli import main; sys.exit(main(sys.argv[1:]))"
)


def _launch_on_domain(run_dir: Path, domain: int, duration_s: float) -> subprocess.Popen:
    """A launch forced onto ``domain`` whoever else is on it; its stderr in RUN_DIR.stderr."""
    lock_dir = run_dir.with_name(f"{run_dir.name}-locks")
    lock_dir.mkdir()
    err = open(run_dir.with_suffix(".stderr"), "w")  # noqa: SIM115 (the child keeps it)
    return subprocess.Popen(
        [
            sys.executable, "-c", _UNGUARDED_LAUNCH, "launch", str(HOVER), "--out", str(run_dir),
            "--compose-adaptation", "--no-plot", "--domain-id", str(domain), "--duration", str(duration_s),
        ],
        stdout=subprocess.PIPE,
        stderr=err,
        text=True,
        env={**os.environ, "NSB_TRANSPORT_DOMAIN_LOCK_DIR": str(lock_dir)},
    )  # fmt: skip


# What the graph's nodes take: where a node sees another run (its messages or its publishers).
TAKEN_TOPICS = {*lockstep.graph_topics(4), *(f"/uav{i}/fallback_events" for i in range(1, 5))}


def _run_id(run_dir: Path) -> str:
    return re.search(r"nsb-transport launch: run ([0-9a-f]+),", _stderr(run_dir)).group(1)


def test_two_launches_forced_onto_one_domain_detect_each_other(tmp_path):
    """Two launches on the same domain id (both locks bypassed): each sees the other's traffic
    and stops with one line naming the foreign run and the topic, exit 1, and a summary that
    says so; neither reports a complete run (issue 13 case 3: one ran on the other's commands
    and said `complete: true`)."""
    domain = 200 + os.getpid() % 30
    first = _launch_on_domain(tmp_path / "a", domain, 120.0)
    second = None
    try:
        _wait_graph_up(tmp_path / "a", first)
        second = _launch_on_domain(tmp_path / "b", domain, 120.0)
        second.communicate(timeout=300)
        first.communicate(timeout=300)
    finally:
        for launcher in (first, second):
            if launcher is not None:
                launcher.kill()
                launcher.wait()
    runs = {name: _run_id(tmp_path / name) for name in ("a", "b")}
    assert runs["a"] != runs["b"]
    for name, other in (("a", "b"), ("b", "a")):
        run_dir = tmp_path / name
        err = _stderr(run_dir)
        assert (first if name == "a" else second).returncode == 1, err
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["run_id"] == runs[name] and not summary["complete"]
        assert summary["foreign_run"]["run_id"] == runs[other], summary.get("error")
        topic = summary["foreign_run"]["topic"]
        assert topic in TAKEN_TOPICS, topic
        # The launcher says it in one line: the foreign run and the topic.
        lines = [line for line in err.splitlines() if f"foreign run '{runs[other]}'" in line]
        assert lines and f"on {topic}" in lines[0], err
        assert summary["error"] in lines[0], err
    # A's bag is closed readable and says whose it is.
    bag = read_run(tmp_path / "a" / "bag")
    assert bag.custom_data["nsb_transport.run_id"] == runs["a"]


def test_a_node_killed_with_9_is_reported_and_its_shared_memory_removed(tmp_path):
    run_dir = tmp_path / "run"
    launcher = _launch(run_dir, "--mode", "realtime", "--duration", "5")
    try:
        pids = _wait_graph_up(run_dir, launcher)
        victim = pids["/adaptation"]
        owned = isolation.shm_locks_of(victim)
        assert owned  # its Fast DDS segments (and port) in /dev/shm
        time.sleep(1.5)  # the launcher notes the nodes' segments every second
        os.kill(victim, signal.SIGKILL)
        launcher.communicate(timeout=120)
    finally:
        launcher.kill()
        launcher.wait()
    err = _stderr(run_dir)
    assert f"node /adaptation (pid {victim}) was killed by SIGKILL" in err
    assert "Fast DDS files" in err
    left = [
        name
        for name in owned
        if (isolation.SHM_DIR / name).exists() or (isolation.SHM_DIR / f"{name}_el").exists()
    ]
    assert not left
    assert launcher.returncode in (0, 1)  # the run ends (fallback: hover); checks decide


def test_a_controller_killed_in_real_time_is_a_fallback_event_of_every_vehicle(tmp_path):
    """kill -9 of the controller in a real-time launch: every adaptation node holds its last v_c
    for fallback_hold_s (1 s), then hovers; each step is in summary.json's fallback_events (time,
    node, what) and on the launcher's console."""
    run_dir = tmp_path / "run"
    launcher = _launch(run_dir, "--mode", "realtime", "--duration", "6")
    try:
        pids = _wait_graph_up(run_dir, launcher)
        time.sleep(2.0)
        os.kill(pids["/controller"], signal.SIGKILL)
        launcher.communicate(timeout=180)
    finally:
        launcher.kill()
        launcher.wait()
    summary = json.loads((run_dir / "summary.json").read_text())
    events = summary["graph"]["fallback_events"]
    bag = read_run(run_dir / "bag")
    for vehicle in range(1, 5):
        node = f"/uav{vehicle}/adaptation"
        mine = [e for e in events if e["node"] == node]
        assert all(e["lost"] == "/controller" and e["vehicle"] == vehicle for e in mine)
        timeout, hover = mine[-2:]  # earlier ones: late v_c on a loaded machine, recovered
        assert (timeout["event"], hover["event"]) == ("v_c_timeout", "hover")
        # Silent since the controller's last v_c (recorded; on a loaded machine the controller
        # may die before its first, and the stream is silent from the start) for just over the
        # 0.1 s timeout...
        v_c = bag.get(f"/uav{vehicle}/cmd_vel")
        last_v_c_s = v_c.stamp_s[-1] if v_c is not None and len(v_c) else 0.0
        assert abs(timeout["t_s"] - timeout["silent_s"] - last_v_c_s) < 1.0 / 60.0 + 1e-9
        assert 0.1 < timeout["silent_s"] < 0.1 + 0.0021
        # ... then held for 1 s of sim time before hovering, to within one 2 ms period.
        assert 1.0 <= hover["t_s"] - timeout["t_s"] < 1.0 + 0.0021
        assert hover["t_s"] < summary["sim_time_s"]
    assert len(bag["/sim/events"]) == len(events)  # every event on /sim/events too
    printed = [line for line in _stderr(run_dir).splitlines() if "fallback: t = " in line]
    assert len(printed) == len(events)
