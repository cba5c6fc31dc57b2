"""ros2 launch nsb_transport nsb_transport.launch.py scenario:=FILE [mode:=lockstep|realtime]
[duration:=S] [bag_dir:=DIR] [network:=false]: the node graph of ``nsb-transport launch`` for
machines with ros2launch (the simulator, the controller, one adaptation node per vehicle, the
recorder). As there, DDS runs on loopback and shared memory only unless ``network:=true`` (the
profile is written next to the bag); the domain is ROS_DOMAIN_ID's (no lock: pick a free one)."""

import os
from pathlib import Path

from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription
from nsb_ros.isolation import write_loopback_profile
from nsb_transport.scenario import load_scenario


def _dds(context) -> list:
    if LaunchConfiguration("network").perform(context).lower() == "true":
        return [SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")]
    bag_dir = Path(LaunchConfiguration("bag_dir").perform(context)).resolve()
    bag_dir.parent.mkdir(parents=True, exist_ok=True)
    profile = write_loopback_profile(
        bag_dir.parent / "fastdds_loopback.xml", int(os.environ.get("ROS_DOMAIN_ID", "0"))
    )
    # rmw's LOCALHOST range would add sockets on every interface (nsb_ros.isolation).
    return [
        SetEnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", "SYSTEM_DEFAULT"),
        SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE", str(profile)),
        SetEnvironmentVariable("FASTDDS_DEFAULT_PROFILES_FILE", str(profile)),
    ]


def _nodes(context):
    scenario = LaunchConfiguration("scenario").perform(context)
    mode = LaunchConfiguration("mode").perform(context)
    n = len(load_scenario(scenario).vehicle_pos_enu)
    common = {"scenario": scenario, "mode": mode, "use_sim_time": True}
    waited = ["/controller", "/recorder"] + [f"/uav{i}/adaptation" for i in range(1, n + 1)]
    nodes = [
        Node(package="nsb_transport", executable="recorder_node", name="recorder", prefix="nice -n 10",
             parameters=[{"bag_dir": LaunchConfiguration("bag_dir").perform(context), "n_vehicles": n}]),
        Node(package="nsb_transport", executable="controller_node", name="controller", parameters=[common]),
        Node(package="nsb_transport", executable="sim_node", name="sim",
             parameters=[{**common, "duration_s": float(LaunchConfiguration("duration").perform(context)),
                          "wait_for_nodes": waited}]),
    ]  # fmt: skip
    nodes += [
        Node(package="nsb_transport", executable="adaptation_node", name="adaptation", namespace=f"uav{i}",
             parameters=[common])
        for i in range(1, n + 1)
    ]  # fmt: skip
    return nodes


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [
            DeclareLaunchArgument("scenario", description="scenario file (YAML)"),
            DeclareLaunchArgument("mode", default_value="lockstep"),
            DeclareLaunchArgument("duration", default_value="0.0", description="s; 0: the scenario's"),
            DeclareLaunchArgument("bag_dir", default_value="bag"),
            DeclareLaunchArgument("network", default_value="false", description="DDS on every interface"),
            OpaqueFunction(function=_dds),
            OpaqueFunction(function=_nodes),
        ]
    )
