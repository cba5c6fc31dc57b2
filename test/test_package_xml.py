"""package.xml is complete (issue 11, item 5): every third-party module the package's code
imports (found by walking its source with ast) has its rosdep key as an exec_depend, every module
the tests import as an exec_depend or test_depend, no key is left that nothing imports, and the
keys rosdistro lacks are defined, as pip packages pinned in requirements.lock, in
rosdep/nsb_transport.yaml."""

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DIRS = ("nsb_transport", "nsb_ros", "sim_node", "controller_node", "adaptation_node", "launch")
PROJECT_ROSDEP = ROOT / "rosdep" / "nsb_transport.yaml"

# ROS packages: the module is the package, and the package name is its rosdep key.
ROS_PACKAGES = {
    "builtin_interfaces",
    "geometry_msgs",
    "launch",
    "launch_ros",
    "nav_msgs",
    "nsb_transport_msgs",  # msg_defs/, built with the package
    "rcl_interfaces",
    "rclpy",
    "rosgraph_msgs",
    "rosidl_adapter",
    "sensor_msgs",
    "std_msgs",
    "tf2_msgs",  # msg_defs/tf2_msgs where no ROS install has it (scripts/env.sh)
    "visualization_msgs",
}
# Python modules (a dotted prefix for a namespace package) -> rosdep key.
PYTHON_KEYS = {
    "backports.zstd": "python3-backports-zstd-pip",
    "dask": "python3-distributed-pip",
    "distributed": "python3-distributed-pip",
    "foxglove": "python3-foxglove-sdk-pip",
    "matplotlib": "python3-matplotlib",
    "mcap": "python3-mcap-pip",
    "mcap_ros2": "mcap-ros2-support",
    "mpl_toolkits": "python3-matplotlib",
    "numba": "python3-numba",
    "numpy": "python3-numpy",
    "pyarrow": "python3-pyarrow-pip",
    "pytest": "python3-pytest",
    "rosbags": "python3-rosbags-pip",
    "scipy": "python3-scipy",
    "websockets": "python3-websockets-pip",
    "yaml": "python3-yaml",
}
# Keys of these modules that rosdistro's rosdep/python.yaml defines (looked up in August 2026);
# the others must be in PROJECT_ROSDEP.
ROSDISTRO_KEYS = {
    "mcap-ros2-support",
    "python3-matplotlib",
    "python3-numba",
    "python3-numpy",
    "python3-pytest",
    "python3-rosbags-pip",
    "python3-scipy",
    "python3-yaml",
}


def first_party(root: Path) -> set[str]:
    """The package's own top-level modules: the Python packages at the repository root."""
    return {p.parent.name for p in root.glob("*/__init__.py")}


def imports(directories: list[Path]) -> dict[str, set[str]]:
    """Absolute imports of every .py file under ``directories`` (dotted names; ``from a import
    b`` gives ``a.b``) -> the files."""
    found: dict[str, set[str]] = {}
    for directory in directories:
        for path in sorted(directory.rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    # module.name: `from backports import zstd` imports backports.zstd
                    names = [f"{node.module}.{alias.name}" for alias in node.names]
                else:
                    continue
                for name in names:
                    found.setdefault(name, set()).add(str(path.relative_to(directory.parent)))
    return found


def key_of(module: str) -> tuple[str, str | None]:
    """(the module's distribution root: top-level module or namespace prefix, its rosdep key
    or None if the tables lack it)."""
    top = module.split(".")[0]
    if top in ROS_PACKAGES:
        return top, top
    for prefix, key in PYTHON_KEYS.items():
        if module == prefix or module.startswith(prefix + "."):
            return prefix, key
    return top, None


def undeclared(found: dict[str, set[str]], declared: set[str], own: set[str]) -> list[str]:
    """One line per third-party module (root) whose key is unknown or not in ``declared``."""
    problems: dict[str, str] = {}
    for module, files in sorted(found.items()):
        top = module.split(".")[0]
        if top in own or top in sys.stdlib_module_names:
            continue
        root, key = key_of(module)
        where = ", ".join(sorted(files)[:3])
        if key is None:
            problems.setdefault(root, f"{root} ({where}): no rosdep key in this test's tables")
        elif key not in declared:
            problems.setdefault(root, f"{root} ({where}): its key {key} is not declared in package.xml")
    return list(problems.values())


def _depends(kind: str) -> set[str]:
    tree = ET.parse(ROOT / "package.xml")
    return {element.text.strip() for element in tree.getroot().iter(kind)}


def test_the_package_is_the_five_modules_setup_installs():
    assert first_party(ROOT) == {"nsb_transport", "nsb_ros", "sim_node", "controller_node", "adaptation_node"}


def test_every_third_party_import_of_the_package_is_an_exec_depend():
    found = imports([ROOT / d for d in PACKAGE_DIRS])
    prefixes = {".".join(m.split(".")[:k]) for m in found for k in range(1, m.count(".") + 2)}
    assert {"numba", "rosbags", "backports.zstd", "builtin_interfaces.msg", "matplotlib"} <= prefixes
    assert undeclared(found, _depends("exec_depend"), first_party(ROOT)) == []


def test_every_third_party_import_of_the_tests_is_declared():
    found = imports([ROOT / "test"])
    declared = _depends("exec_depend") | _depends("test_depend")
    assert undeclared(found, declared, first_party(ROOT)) == []


def test_no_key_is_declared_that_nothing_imports():
    own = first_party(ROOT)
    package = {key_of(m)[1] for m in imports([ROOT / d for d in PACKAGE_DIRS]) if m.split(".")[0] not in own}
    tests = {key_of(m)[1] for m in imports([ROOT / "test"]) if m.split(".")[0] not in own}
    assert _depends("exec_depend") == package - {None}
    assert _depends("test_depend") == tests - package - {None}


def test_keys_rosdistro_lacks_are_pip_packages_of_the_lock_file():
    keys = yaml.safe_load(PROJECT_ROSDEP.read_text())
    declared = _depends("exec_depend") | _depends("test_depend")
    assert {k for k in declared if k not in ROS_PACKAGES and k not in ROSDISTRO_KEYS} == set(keys)
    assert not set(keys) & ROSDISTRO_KEYS  # no shadowing of rosdistro's own keys
    pinned = {
        line.split("==")[0].lower()
        for line in (ROOT / "requirements.lock").read_text().splitlines()
        if "==" in line and not line.startswith("#")
    }
    for key, platforms in keys.items():
        assert key.endswith("-pip") and set(platforms) == {"debian", "ubuntu"}, key
        for rule in platforms.values():
            assert rule["pip"]["packages"] and {p.lower() for p in rule["pip"]["packages"]} <= pinned, key


@pytest.mark.parametrize(
    ("source", "flagged"),
    [
        ("import requests\n", ["requests"]),
        ("def f():\n    from foxglove.websocket import Server\n", ["foxglove"]),
        ("import backports.lzma\n", ["backports"]),
        ("from numpy.linalg import norm\nimport json\nfrom . import sibling\n", []),
        ("from backports import zstd\n", ["backports.zstd"]),
    ],
)
def test_a_new_undeclared_import_is_flagged(tmp_path, source, flagged):
    package = tmp_path / "nsb_transport"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "new.py").write_text(source)
    problems = undeclared(imports([package]), {"python3-numpy"}, {"nsb_transport"})
    assert [p.split(" ")[0] for p in problems] == flagged
