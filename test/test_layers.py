"""Clean layers (issue 10, item 7), with the real tools: the import contracts of .importlinter hold
and fail on a new cycle or a layer broken; the CLI finds the ROS commands through the installed
entry points and runs without ROS; mypy's configuration fails on a type error."""

import os
import shutil
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from nsb_transport.cli import build_parser
from nsb_transport.commands import COMMAND_GROUP, EXIT_BAD_INPUT

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PACKAGES = ("nsb_transport", "nsb_ros", "sim_node", "controller_node", "adaptation_node")
TIMEOUT_S = 300
RUN_TIMEOUT_S = 900  # a run compiles the numba kernels when their cache is cold (changed sources)
# nsb-transport with every rclpy import failing as it does where ROS is not installed.
WITHOUT_ROS = (
    "import sys; sys.modules['rclpy'] = None; "
    "from nsb_transport.cli import main; sys.exit(main(sys.argv[1:]))"
)


def _lint_imports(root: Path) -> subprocess.CompletedProcess:
    """lint-imports on the packages under ``root`` with the project's contracts."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    command = [str(BIN / "lint-imports"), "--no-cache", "--config", str(ROOT / ".importlinter")]
    return subprocess.run(command, cwd=root, env=env, capture_output=True, text=True, timeout=TIMEOUT_S)


@pytest.fixture(scope="module")
def packages_copy(tmp_path_factory) -> Path:
    """A copy of the project's Python packages (no caches) to break on purpose."""
    root = tmp_path_factory.mktemp("layers")
    for name in PACKAGES:
        shutil.copytree(ROOT / name, root / name, ignore=shutil.ignore_patterns("__pycache__"))
    return root


def test_the_import_contracts_hold():
    done = _lint_imports(ROOT)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.parametrize(
    ("module", "statement"),
    [
        ("nsb_transport/frames.py", "import nsb_transport.engine"),  # a cycle across packages
        ("nsb_transport/vehicles/kind.py", "import nsb_transport.vehicles.fleet"),  # inside one
        ("nsb_transport/control/controller.py", "import nsb_transport.sim.testbed"),  # sim | control
        ("nsb_transport/scenario/schema.py", "import nsb_transport.runner"),  # a layer above
        ("nsb_transport/cli.py", "import nsb_ros.launch"),  # the library importing the ROS tools
        ("nsb_transport/runner.py", "import rclpy"),  # ... or ROS itself
    ],
)
def test_the_contracts_fail_on_a_new_cycle_or_a_broken_layer(packages_copy, module, statement):
    path = packages_copy / module
    original = path.read_text()
    assert _lint_imports(packages_copy).returncode == 0
    try:
        path.write_text(original + f"\n{statement}  # noqa\n")
        done = _lint_imports(packages_copy)
    finally:
        path.write_text(original)
    assert done.returncode == 1, done.stdout + done.stderr


def test_the_ros_commands_come_from_the_installed_entry_points():
    found = {entry.name: entry.load() for entry in entry_points(group=COMMAND_GROUP)}
    assert set(found) >= {"launch", "replay"}
    subcommands = next(a for a in build_parser()._actions if a.dest == "command").choices
    for name, module in found.items():
        assert module.__name__.startswith("nsb_ros.")
        assert subcommands[name].get_default("func").args == (name, module.run)


def _without_ros(*args: str, timeout_s: float = TIMEOUT_S) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", WITHOUT_ROS, *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def test_without_ros_the_cli_runs_and_the_ros_commands_say_so_in_one_line(tmp_path):
    scenario = tmp_path / "hover.yaml"
    scenario.write_text(
        "name: hover_no_ros\nduration: 1.0\nvehicles:\n  count: 2\nformation:\n  side: 4.0\n"
        "rho: even\npath:\n  type: hover\n  point: [0.0, 0.0, 10.0]\n"
    )
    run_dir = tmp_path / "run"
    done = _without_ros(
        "run", str(scenario), "--out", str(run_dir), "--no-plot", "--quiet", timeout_s=RUN_TIMEOUT_S
    )
    assert done.returncode in (0, 1), done.stderr  # 1: a 1 s hover may miss a check
    assert (run_dir / "summary.json").is_file() and (run_dir / "bag").is_dir()

    assert _without_ros("--help").returncode == 0
    launch = _without_ros("launch", str(scenario))
    assert launch.returncode == EXIT_BAD_INPUT
    assert len(launch.stderr.splitlines()) == 1, launch.stderr
    # replay imports rclpy only to publish: the same one line when it gets there.
    replay = _without_ros("replay", str(run_dir))
    assert replay.returncode == EXIT_BAD_INPUT
    assert len(replay.stderr.splitlines()) == 1, replay.stderr


GOOD = "def twice(x: int) -> int:\n    return 2 * x\n"


@pytest.mark.parametrize(
    "broken",
    [
        "def twice(x: int) -> str:\n    return 2 * x\n",  # a type error
        "def twice(x):\n    return 2 * x\n",  # disallow_untyped_defs
        "def twice(x: int) -> int:\n    return 2 * x  # type: ignore[operator]\n",  # warn_unused_ignores
        "def twice(x: int = None) -> int:\n    return 2 * (x or 1)\n",  # no_implicit_optional
    ],
)
def test_mypy_with_the_project_configuration_fails_on_a_type_error(tmp_path, broken):
    module = tmp_path / "typed_module.py"

    command = [str(BIN / "mypy"), "--config-file", str(ROOT / "mypy.ini"), "--no-incremental", str(module)]

    def mypy() -> int:
        return subprocess.run(command, cwd=tmp_path, capture_output=True, timeout=TIMEOUT_S).returncode

    module.write_text(GOOD)
    assert mypy() == 0
    module.write_text(broken)
    assert mypy() == 1
