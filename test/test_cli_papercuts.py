"""CLI papercuts (issue 11, item 6), with real processes: `nsb-transport bench` takes every option
of nsb-transport-bench, output piped into a reader that stops early ends without a traceback,
node errors carry one prefix per line, and `info` shows the run's duration and time range."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from nsb_transport.commands import EXIT_BAD_INPUT, EXIT_PIPE_CLOSED

BIN = Path(sys.executable).parent
NSB = str(BIN / "nsb-transport")
TIMEOUT_S = 300
SCENARIO = """
name: hover_cli
duration: 2.0
vehicles:
  count: 2
formation:
  side: 4.0
rho: even
path:
  type: hover
  point: [0.0, 0.0, 10.0]
"""


def _run(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([NSB, *args], capture_output=True, text=True, timeout=TIMEOUT_S, **kw)


def _no_traceback(stderr: str) -> None:
    assert (
        "Traceback" not in stderr and "BrokenPipeError" not in stderr and "Exception ignored" not in stderr
    ), stderr


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "hover_cli.yaml"
    path.write_text(SCENARIO)
    return path


@pytest.fixture(scope="module")
def run_dir(scenario) -> Path:
    out = scenario.parent / "run"
    done = _run("run", str(scenario), "--out", str(out), "--no-plot", "--quiet")
    assert done.returncode in (0, 1), done.stderr  # 1: a 2 s hover may miss a check
    return out


def test_bench_help_lists_every_option():
    done = _run("bench", "--help")
    assert done.returncode == 0, done.stderr
    for option in (
        "--sim-seconds",
        "--segment-seconds",
        "--quick",
        "--chunk-steps",
        "--cpu",
        "--runner",
        "--cold",
        "--no-bag",
        "--kind",
    ):
        assert option in done.stdout
    assert done.stdout.startswith("usage: nsb-transport bench")


def test_bench_options_run_through_nsb_transport_bench():
    cpu = max(os.sched_getaffinity(0))
    done = _run(
        "bench",
        "--quick",
        "--sim-seconds",
        "0.2",
        "--segment-seconds",
        "0.1",
        "--chunk-steps",
        "4",
        "--cpu",
        str(cpu),
    )
    assert done.returncode in (0, 1), done.stderr  # 1: below the 20x target on a loaded machine
    assert f"4 physics steps per call, one core (cpu {cpu})" in done.stdout
    (row,) = [line.split() for line in done.stdout.splitlines() if line.split()[:2] == ["4", "39"]]
    assert float(row[3]) == pytest.approx(0.2)  # simulated seconds of the one (--quick) row


def test_bench_runner_times_the_embedded_runner_on_a_scenario(scenario):
    done = _run("bench", "--runner", str(scenario))
    assert done.returncode in (0, 1), done.stderr
    assert f"embedded-runner benchmark: {scenario}" in done.stdout
    (row,) = [line.split() for line in done.stdout.splitlines() if line.split()[:1] == ["warm"]]
    assert float(row[1]) == pytest.approx(2.0, abs=0.01)


@pytest.mark.parametrize(
    ("args", "complaint"),
    [
        (["--sim-seconds", "0"], "argument --sim-seconds: must be > 0"),
        (["--chunk-steps", "1.5"], "argument --chunk-steps: invalid int value"),
        (["--cpu", "4096"], "argument --cpu: core 4096 is not one this process may use"),
        (["--runner", "/no/such.yaml"], "argument --runner: no scenario file /no/such.yaml"),
        (["--kind", "blimp"], "argument --kind: invalid choice: 'blimp'"),
    ],
)
def test_bad_bench_options_are_one_error_line(args, complaint):
    done = _run("bench", *args)
    assert done.returncode == EXIT_BAD_INPUT
    assert done.stderr.splitlines()[-1].startswith("nsb-transport bench: error: " + complaint)
    _no_traceback(done.stderr)


def test_info_shows_the_duration_and_time_range(run_dir):
    done = _run("info", str(run_dir))
    assert done.returncode == 0, done.stderr
    meta = yaml.safe_load((run_dir / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    start, duration = meta["starting_time"]["nanoseconds_since_epoch"], meta["duration"]["nanoseconds"]
    assert (start, duration) == (0, 2_000_000_000)
    (line,) = [line for line in done.stdout.splitlines() if line.startswith("bag: ")]
    assert line.endswith("(complete), 2.000 s of sim time, t = 0.000 .. 2.000 s")


@pytest.mark.parametrize(
    "args",
    [["info", "RUN"], ["info", "RUN", "--json"], ["bench", "--quick", "--sim-seconds", "0.1"], ["--help"]],
)
def test_closed_stdout_ends_the_command_without_a_traceback(run_dir, args):
    """The reader is gone before the command writes its first line."""
    command = [NSB, *(str(run_dir) if a == "RUN" else a for a in args)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    process.stdout.close()
    stderr = process.stderr.read()
    status = process.wait(timeout=TIMEOUT_S)
    _no_traceback(stderr)
    assert stderr == ""
    # argparse's --help drops a failed write itself (exit 0); the commands end EXIT_PIPE_CLOSED.
    assert status == (0 if args == ["--help"] else EXIT_PIPE_CLOSED)


def test_info_piped_into_head(run_dir, tmp_path):
    """`nsb-transport info RUN --json | head -1` with a summary as large as a paper run's (205 kB,
    beyond the 64 kB a pipe holds, so the writer is still writing when head exits)."""
    big = tmp_path / "run"
    shutil.copytree(run_dir, big)
    summary = json.loads((big / "summary.json").read_text())
    summary["zones"] = [{"start_s": 0.1 * k, "end_s": 0.1 * k + 0.05, "kind": "padding"} for k in range(4000)]
    (big / "summary.json").write_text(json.dumps(summary))
    assert (big / "summary.json").stat().st_size > 200_000
    done = subprocess.run(
        ["bash", "-c", 'set -o pipefail; "$0" info "$1" --json | head -1', NSB, str(big)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert done.stdout == f"run directory: {big}\n"
    _no_traceback(done.stderr)
    assert done.stderr == ""
    assert done.returncode == EXIT_PIPE_CLOSED  # pipefail: the status of nsb-transport


@pytest.mark.parametrize(
    ("program", "args", "line"),
    [
        ("controller_node", [], "parameter scenario \\(a scenario file\\) is required"),
        ("sim_node", [], "parameter scenario \\(a scenario file\\) is required"),
        ("adaptation_node", [], "parameter scenario \\(a scenario file\\) is required"),
        ("recorder_node", [], "parameter bag_dir is required \\(the bag directory to create\\)"),
        # the loader's message, which does not name the node
        ("controller_node", ["-p", "scenario:=/no/such.yaml"], ".*/no/such.yaml.*"),
        (
            "adaptation_node",
            ["-p", "scenario:=SCENARIO", "-p", "vehicle:=9"],
            "vehicle must be in 1..2 .*, got 9",
        ),
    ],
)
def test_node_errors_carry_one_prefix_per_line(scenario, program, args, line):
    pytest.importorskip("rclpy")
    env = dict(
        os.environ, ROS_DOMAIN_ID=str(225 + os.getpid() % 7), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"
    )
    ros_args = [f"scenario:={scenario}" if a == "scenario:=SCENARIO" else a for a in args]
    command = [str(BIN / program), *(["--ros-args", *ros_args] if ros_args else [])]
    done = subprocess.run(command, capture_output=True, text=True, timeout=TIMEOUT_S, env=env)
    assert done.returncode == EXIT_BAD_INPUT
    (error,) = done.stderr.splitlines()
    assert re.fullmatch(f"{program}: {line}", error), error
    assert error.count(f"{program}:") == 1, error
