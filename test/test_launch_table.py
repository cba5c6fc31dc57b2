"""``launch/nsb_transport.launch.py`` and ``nsb-transport launch`` start one graph (issue 11,
item 4): the launch file's description, read without ros2launch (the table ``node_table`` it
builds its ``launch_ros`` nodes from), against the command lines the launcher starts, parsed
back: the same processes, running the same code, with the same parameters, namespaces,
arguments and niceness, for each combination of the options both offer."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest
import yaml

from nsb_ros import launch
from nsb_ros.graph_table import NodeSpec
from nsb_transport.cli import build_parser
from nsb_transport.live import LIVE_PORT

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / "launch" / "nsb_transport.launch.py"
SCENARIO = ROOT / "scenarios" / "hover_unequal_load.yaml"
N_VEHICLES = 4  # hover_unequal_load's fleet


def _launch_file():
    spec = importlib.util.spec_from_file_location("nsb_transport_launch", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _console_scripts() -> dict[str, str]:
    """Console script -> module whose main() it runs, from setup.py."""
    text = (ROOT / "setup.py").read_text()
    return dict(re.findall(r'"(\w+) = ([\w.]+):main"', text))


def _launcher_processes(monkeypatch, run_dir: Path, **options) -> dict[str, tuple]:
    """What ``launch.start_graph`` starts, as name -> (module, arguments, namespace, parameters,
    niceness), read back from each command line (the processes are not run)."""
    started = []
    monkeypatch.setattr(
        launch.Graph,
        "start",
        lambda self, name, argv, env, log_dir, nice=0: started.append((name, argv, nice)),
    )
    graph = launch.start_graph(SCENARIO, run_dir, **options)
    graph.close()
    processes = {}
    for name, argv, nice in started:
        assert argv[:2] == [sys.executable, "-c"]
        module = re.fullmatch(r"import sys; from ([\w.]+) import main; sys.exit\(main\(\)\)", argv[2]).group(
            1
        )
        split = argv.index("--ros-args")
        parameters, namespace, rest = {}, "", argv[split + 1 :]
        for flag, value in zip(rest[::2], rest[1::2], strict=True):
            key, _, text = value.partition(":=")
            if flag == "-p":
                parameters[key] = yaml.safe_load(text)  # as rcl reads a -p value
            else:
                assert (flag, key) == ("-r", "__ns")
                namespace = text
        processes[name] = (module, tuple(argv[3:split]), namespace, parameters, nice)
    assert [name for name, _, _ in started][-1] == "/sim"  # it waits for the others
    return processes


def _launch_file_processes(
    arguments: dict[str, str], run_dir: Path
) -> tuple[dict[str, tuple], list[NodeSpec]]:
    module = _launch_file()
    defaults = {name: default for name, default, _ in module.LAUNCH_ARGUMENTS if default is not None}
    table = module.node_table({**defaults, **arguments}, run_dir)
    scripts = _console_scripts()
    processes = {}
    for spec in table:
        # launch_ros runs the package's console script: the same main() as the launcher's.
        assert scripts[spec.executable] == spec.module
        # launch_ros hands parameters over as YAML of these values: the -p readings above.
        processes[spec.name] = (spec.module, spec.arguments, spec.namespace, dict(spec.parameters), spec.nice)
    return processes, table


CASES = {
    "defaults": ({}, {}),
    "composed-realtime": (
        {"compose_adaptation": True, "mode": "realtime", "duration_s": 2.5},
        {"compose_adaptation": "true", "mode": "realtime", "duration": "2.5"},
    ),
    "separate-recorder-live": (
        {"separate_recorder": True, "live_port": 9123},
        {"separate_recorder": "true", "live": "true", "live_port": "9123"},
    ),
    "live-in-sim": ({"live_port": LIVE_PORT}, {"live": "true"}),
    "no-record": ({"record": False}, {"record": "false"}),
}


@pytest.mark.parametrize("case", CASES)
def test_the_launch_file_starts_what_the_launcher_starts(monkeypatch, tmp_path, case):
    launcher_options, launch_arguments = CASES[case]
    launcher_options, launch_arguments = (
        {**launcher_options, "run_id": "ab12"},
        {**launch_arguments, "run_id": "ab12"},
    )
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    launcher = _launcher_processes(monkeypatch, run_dir, **launcher_options)
    launch_file, table = _launch_file_processes(
        {"scenario": str(SCENARIO), "run_dir": str(run_dir), **launch_arguments}, run_dir
    )
    assert launch_file == launcher
    assert "launch" not in sys.modules and "launch_ros" not in sys.modules

    # What issue 11 found missing from the launch file, now from the table for both.
    sim = launcher["/sim"][3]
    assert sim["run_dir"] == str(run_dir)  # summary.json
    record = launcher_options.get("record", True)
    live_port = launcher_options.get("live_port", 0)
    if launcher_options.get("separate_recorder"):
        recorder = launcher["/recorder"][3]
        assert recorder["use_sim_time"] is True  # /markers stamped with sim time
        assert recorder["bag_dir"] == str(run_dir / "bag") and "record_bag_dir" not in sim
        assert recorder.get("live_port", 0) == live_port and "live_port" not in sim
        assert launcher["/recorder"][4] == launch.RECORDER_NICE
    elif record:
        assert sim["record_bag_dir"] == str(run_dir / "bag") and "/recorder" not in launcher
        assert sim.get("live_port", 0) == live_port  # read by the recorder in that process
    else:
        assert "record_bag_dir" not in sim and "/recorder" not in sim["wait_for_nodes"]
    adaptation = [spec for spec in table if spec.module == "adaptation_node.adaptation_node"]
    assert len(adaptation) == (1 if launcher_options.get("compose_adaptation") else N_VEHICLES)


def test_the_launch_files_defaults_are_the_launchers():
    """Launch arguments left out mean what the launcher's options left out mean."""
    module = _launch_file()
    defaults = {name: default for name, default, _ in module.LAUNCH_ARGUMENTS}
    options = build_parser().parse_args(["launch", str(SCENARIO)])
    assert defaults["mode"] == options.mode
    assert float(defaults["duration"]) == float(options.duration or 0.0)
    assert (defaults["compose_adaptation"] == "true") == options.compose_adaptation
    assert (defaults["separate_recorder"] == "true") == options.separate_recorder
    assert (defaults["record"] == "true") == (not options.no_record)
    assert (defaults["network"] == "true") == options.network
    assert (defaults["live"] == "true") == options.live
    assert int(defaults["live_port"]) == options.live_port == LIVE_PORT


def test_bad_launch_arguments_are_named():
    module = _launch_file()
    defaults = {name: default for name, default, _ in module.LAUNCH_ARGUMENTS if default is not None}
    arguments = {**defaults, "scenario": str(SCENARIO), "compose_adaptation": "yes"}
    with pytest.raises(ValueError, match="compose_adaptation must be true or false"):
        module.node_table(arguments, Path("unused"))
    with pytest.raises(ValueError, match="live view needs the recorder"):
        module.node_table(
            {**defaults, "scenario": str(SCENARIO), "record": "false", "live": "true"}, Path("x")
        )
