"""ros2 launch nsb_transport nsb_transport.launch.py scenario:=FILE [mode:=lockstep|realtime]
[duration:=S] [run_dir:=DIR] [network:=false] [compose_adaptation:=false]
[separate_recorder:=false] [record:=true] [live:=false] [live_port:=8765] [run_id:=ID]: the node
graph of ``nsb-transport launch`` for machines with ros2launch, built from the same table
(``nsb_ros.graph_table``): the simulator (writing ``run_dir/summary.json``), the controller, one
adaptation node per vehicle, the recorder (bag ``run_dir/bag``; in the simulator's process unless
``separate_recorder:=true``; with ``live:=true`` it serves the Foxglove live view on
127.0.0.1:``live_port``). As there, DDS runs on loopback and shared memory only unless
``network:=true`` (the profile is written into the run directory); the domain is ROS_DOMAIN_ID's
(no lock: pick a free one). launch and launch_ros are imported only by
``generate_launch_description``: ``node_table`` is the whole graph, readable without them."""

import os
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path

from nsb_ros.graph_table import PACKAGE, NodeSpec, graph_nodes
from nsb_ros.isolation import write_loopback_profile
from nsb_ros.launch import PROFILE_NAME
from nsb_ros.run_id import new_run_id
from nsb_transport.live import LIVE_PORT
from nsb_transport.scenario import load_scenario

# name, default (None: required), description
LAUNCH_ARGUMENTS = (
    ("scenario", None, "scenario file (YAML)"),
    ("mode", "lockstep", "lockstep or realtime"),
    ("duration", "0.0", "simulated seconds; 0: the scenario's"),
    ("run_dir", "", "run directory to create; empty: bags/<scenario>-graph-<date>"),
    ("network", "false", "DDS on every interface"),
    ("compose_adaptation", "false", "all adaptation nodes in one process"),
    ("separate_recorder", "false", "the recorder in its own process"),
    ("record", "true", "record the bag (no: no recorder)"),
    ("live", "false", "serve the run to Foxglove (WebSocket on 127.0.0.1:live_port)"),
    ("live_port", str(LIVE_PORT), "TCP port of the live view"),
    ("run_id", "", "the run's id (nsb_ros.run_id); empty: a new one"),
)


def _flag(arguments: Mapping[str, str], name: str) -> bool:
    value = arguments[name].lower()
    if value not in ("true", "false"):
        raise ValueError(f"launch argument {name} must be true or false, got {arguments[name]!r}")
    return value == "true"


def run_dir_of(arguments: Mapping[str, str]) -> Path:
    """The run directory the launch arguments name (the launcher's default when empty)."""
    if arguments["run_dir"]:
        return Path(arguments["run_dir"])
    name = load_scenario(arguments["scenario"]).name
    return Path("bags") / f"{name}-graph-{datetime.now():%Y%m%d-%H%M%S}"


def node_table(arguments: Mapping[str, str], run_dir: Path) -> list[NodeSpec]:
    """The graph's processes for the launch ``arguments`` (name -> string, as ros2launch holds
    them; every name of LAUNCH_ARGUMENTS) writing ``run_dir``."""
    scenario = arguments["scenario"]
    return graph_nodes(
        scenario,
        run_dir,
        len(load_scenario(scenario).vehicle_pos_enu),
        mode=arguments["mode"],
        compose_adaptation=_flag(arguments, "compose_adaptation"),
        duration_s=float(arguments["duration"]),
        record=_flag(arguments, "record"),
        separate_recorder=_flag(arguments, "separate_recorder"),
        live_port=int(arguments["live_port"]) if _flag(arguments, "live") else 0,
        run_id=arguments["run_id"] or new_run_id(),
    )


def prepare(arguments: Mapping[str, str], run_dir: Path) -> dict[str, str]:
    """Create ``run_dir`` (with its scenario.yaml, as the launcher does); the environment of the
    graph's processes (DDS on loopback unless ``network``)."""
    if (run_dir / "bag").exists():
        raise ValueError(f"run directory {run_dir} holds a bag already (use another run_dir)")
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "scenario.yaml").write_text(Path(arguments["scenario"]).read_text())
    if _flag(arguments, "network"):
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    profile = write_loopback_profile(run_dir / PROFILE_NAME, int(os.environ.get("ROS_DOMAIN_ID", "0")))
    # rmw's LOCALHOST range would add sockets on every interface (nsb_ros.isolation).
    return {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile),
        "FASTDDS_DEFAULT_PROFILES_FILE": str(profile),
    }


def generate_launch_description():
    """The graph for ros2launch; the nodes keep their own names (a process of several nodes,
    the simulator with its recorder or the composed adaptation nodes, is not renamed)."""
    from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    from launch import LaunchDescription

    def graph(context) -> list:
        arguments = {name: LaunchConfiguration(name).perform(context) for name, _, _ in LAUNCH_ARGUMENTS}
        run_dir = run_dir_of(arguments)
        actions = [SetEnvironmentVariable(k, v) for k, v in prepare(arguments, run_dir).items()]
        return actions + [
            Node(
                package=PACKAGE,
                executable=spec.executable,
                namespace=spec.namespace or None,
                parameters=[dict(spec.parameters)],
                arguments=list(spec.arguments),
                prefix=f"nice -n {spec.nice}" if spec.nice else None,
            )
            for spec in node_table(arguments, run_dir)
        ]

    declared = [
        DeclareLaunchArgument(name, description=text)
        if default is None
        else DeclareLaunchArgument(name, default_value=default, description=text)
        for name, default, text in LAUNCH_ARGUMENTS
    ]
    return LaunchDescription([*declared, OpaqueFunction(function=graph)])
