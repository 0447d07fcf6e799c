"""Rovers with a full ROS 2 Jazzy install: the same graph as `vineyard-nav bringup`.

  ros2 launch vineyard_nav navigation.launch.py robot:=jackal
  ros2 launch vineyard_nav navigation.launch.py robot:=husky namespace:=a200_0000 \
      params_file:=/path/to/overrides.yaml use_respawn:=false

The arguments and their meaning are vineyard_nav.bringup_plan's, which also builds the node
list, niceness, Fast DDS profile and per-node arguments: the CLI and this file read the one
plan. params_file takes several files separated by commas, layered over the robot config.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler, Shutdown
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from vineyard_nav.bringup_plan import (
    LOG_LEVELS,
    PARAMETER_ERROR_EXIT_CODE,
    ROBOTS,
    BringupArguments,
    parse_flag,
    plan,
    split_files,
)


def _argument(context, name: str) -> str:
    return LaunchConfiguration(name).perform(context)


def _stop_on_refused_parameters(event, context):
    """As `vineyard-nav bringup`: a node that refused its parameters stops the whole graph."""
    if event.returncode != PARAMETER_ERROR_EXIT_CODE:
        return []
    return [Shutdown(reason=f"{event.action.name} refused its parameters")]


def _nodes(context):
    autostart = _argument(context, "autostart")
    bringup = plan(BringupArguments(
        robot=_argument(context, "robot"),
        namespace=_argument(context, "namespace"),
        params_files=split_files(_argument(context, "params_file")),
        use_sim_time=parse_flag(_argument(context, "use_sim_time")),
        log_level=_argument(context, "log_level"),
        autostart=parse_flag(autostart) if autostart else None,
        use_respawn=parse_flag(_argument(context, "use_respawn")),
    ), share=Path(get_package_share_directory("vineyard_nav")))
    actions = []
    for node in bringup.nodes:
        process = Node(
            package="vineyard_nav", executable=node.executable, name=node.name,
            namespace=bringup.namespace, ros_arguments=node.ros_arguments(with_namespace=False),
            output="screen", respawn=node.respawn, respawn_delay=1.0, prefix=node.prefix,
            additional_env=dict(bringup.environment))
        actions += [process, RegisterEventHandler(OnProcessExit(
            target_action=process, on_exit=_stop_on_refused_parameters))]
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("robot", default_value="jackal", choices=list(ROBOTS),
                              description="config/<robot>.yaml, the base of every node's "
                                          "parameters"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="Robot namespace, e.g. a200_0000; empty: "
                                          "system.namespace of /etc/clearpath/robot.yaml when "
                                          "present, else none; '/' for none"),
        DeclareLaunchArgument("params_file", default_value="",
                              description="Parameters YAML files (comma-separated) layered "
                                          "over the robot config, later ones win"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="Set use_sim_time on every node"),
        DeclareLaunchArgument("log_level", default_value="info", choices=list(LOG_LEVELS),
                              description="Log level of every node"),
        DeclareLaunchArgument("autostart", default_value="",
                              description="true or false: the supervisor starts the mission "
                                          "at once; empty keeps the config's value"),
        DeclareLaunchArgument("use_respawn", default_value="false",
                              description="Restart a node that dies; off, so a crashed "
                                          "controller never drives again with no operator"),
        OpaqueFunction(function=_nodes),
    ])
