"""Both packages build with colcon as on a ROS 2 Jazzy machine: nsb_transport (ament_python) and
nsb_transport_msgs (ament_cmake, rosidl), here over the PyPI wheels of the venv standing in for
the ROS install; the built interface package imports from the install space."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent


def test_colcon_builds_both_packages_and_the_messages_import(tmp_path):
    colcon = VENV_BIN / "colcon"
    assert colcon.exists(), "colcon is pinned in requirements.lock and installed by scripts/env.sh"
    source = tmp_path / "src" / "nsb_transport"
    shutil.copytree(
        REPO, source, ignore=shutil.ignore_patterns(".venv", ".git", "bags", "__pycache__", "build")
    )
    prefix = sys.prefix
    env = dict(os.environ, AMENT_PREFIX_PATH=prefix, CMAKE_PREFIX_PATH=prefix)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    # The interface package lives inside the repository, where colcon does not look by itself.
    build = subprocess.run(
        [str(colcon), "build", "--base-paths", str(source), str(source / "msg_defs")],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    install = tmp_path / "install"
    scripts = install / "nsb_transport" / "lib" / "nsb_transport"
    for name in ("sim_node", "controller_node", "adaptation_node", "recorder_node", "nsb-transport"):
        assert (scripts / name).exists(), name
    assert (install / "nsb_transport" / "share" / "nsb_transport" / "package.xml").exists()
    site = install / "nsb_transport_msgs" / "lib" / "python3.11" / "site-packages"
    probe = subprocess.run(
        [sys.executable, "-c", "import nsb_transport_msgs.msg as m; print(m.__file__); m.ActuatorCommand()"],
        env=dict(env, PYTHONPATH=str(site), LD_LIBRARY_PATH=str(install / "nsb_transport_msgs" / "lib")),
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert probe.returncode == 0, probe.stderr[-2000:]
    assert str(site) in probe.stdout
