"""ament_python package definition: colcon on a ROS 2 Jazzy machine and pip in the project venv."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "nsb_transport"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(
        include=[PACKAGE, f"{PACKAGE}.*", "nsb_ros", "sim_node", "controller_node", "adaptation_node"]
    ),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/scenarios", glob("scenarios/*.yaml")),
        (f"share/{PACKAGE}/scenarios/sweeps", glob("scenarios/sweeps/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="nsb_transport developers",
    maintainer_email="nsb-transport@example.com",
    description="Null-space-based cooperative payload transport with several rotorcraft (ROS 2 Jazzy).",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "nsb-transport = nsb_transport.cli:main",
            "nsb-transport-bench = nsb_transport.bench:main",
            "sim_node = sim_node.sim_node:main",
            "controller_node = controller_node.controller_node:main",
            "adaptation_node = adaptation_node.adaptation_node:main",
            "recorder_node = nsb_ros.recorder:main",
        ],
        # nsb-transport's sub-commands from other packages (nsb_transport.commands): the library's
        # CLI finds the ROS 2 tools here instead of importing them.
        "nsb_transport.commands": [
            "launch = nsb_ros.launch",
            "replay = nsb_ros.replay",
        ],
    },
)
