"""Rovers with a full ROS 2 Jazzy install: the same graph as `vineyard-nav bringup`.

  ros2 launch vineyard_nav navigation.launch.py robot:=jackal namespace:=j100_0000
  ros2 launch vineyard_nav navigation.launch.py robot:=husky namespace:=a200_0000 \
      params_file:=/path/to/overrides.yaml
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

NODES = ("row_detector", "nmpc_controller", "fallback_controller", "target_detector",
         "target_approach", "supervisor")
# As vineyard_nav.tools.bringup: the detector yields to the loop that steers.
PREFIX = {"target_detector": "nice -n 5"}
PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


def _nodes(context):
    share = get_package_share_directory("vineyard_nav")
    robot = LaunchConfiguration("robot").perform(context)
    params = [os.path.join(share, "config", f"{robot}.yaml")]
    extra = LaunchConfiguration("params_file").perform(context)
    if extra:
        params.append(extra)
    namespace = LaunchConfiguration("namespace").perform(context)
    # Shared memory large enough for camera clouds, unless a profile was chosen already.
    environment = {} if os.environ.get(PROFILE_VARIABLE) else {
        PROFILE_VARIABLE: os.path.join(share, "config", "fastdds_large_clouds.xml")}
    return [
        Node(package="vineyard_nav", executable=name, name=name, namespace=namespace,
             parameters=params, output="screen", respawn=True, respawn_delay=1.0,
             prefix=PREFIX.get(name), additional_env=environment)
        for name in NODES
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("robot", default_value="jackal",
                              description="jackal, husky or sim (config/<robot>.yaml)"),
        DeclareLaunchArgument("namespace", default_value="j100_0000",
                              description="Clearpath robot namespace, e.g. a200_0000"),
        DeclareLaunchArgument("params_file", default_value="",
                              description="Extra parameters YAML applied last"),
        OpaqueFunction(function=_nodes),
    ])
