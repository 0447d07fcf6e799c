"""The supervisor's parameter groups beyond SupervisorConfig, and what one set of values builds.

The node's own (start, mission, topics, rates, the stop's zeros and the obstacle hold); the
collision guard, its sensor model, its view and its moving obstacles each declare their
dataclass's fields under a prefix of their own; from one set of values come the supervisor's
config, the guard and the command limits, and the start-up check that names a wrong value.
They are apart from the node (and from rclpy) so the benchmarks and tools build the very
guard the node runs without starting one.
"""

from __future__ import annotations

from typing import Any

from vineyard_nav.core.collision_guard import CollisionGuard
from vineyard_nav.core.collision_guard_config import CollisionGuardConfig
from vineyard_nav.core.moving_obstacles import MovingObstacleConfig
from vineyard_nav.core.nmpc_config import VelocityLimits
from vineyard_nav.core.sensor_model import SensorModel, SensorModelConfig
from vineyard_nav.core.visibility import VisibilityConfig
from vineyard_nav.parameters import (
    ParameterSpec,
    build_config,
    camera_mount,
    consistency_limits,
    dataclass_specs,
)
from vineyard_nav.supervision.context import Mission
from vineyard_nav.supervision.supervisor_config import SupervisorConfig

NODE = (
    ParameterSpec("autostart", False, "Start traversing as soon as the node is up."),
    ParameterSpec("mission", "traverse", "Traverse the row, or traverse and approach targets.",
                  choices=tuple(m.value for m in Mission)),
    ParameterSpec("cmd_vel_topic", "cmd_vel", "The robot's velocity command topic."),
    ParameterSpec("cmd_vel_stamped", False,
                  "Publish TwistStamped (Clearpath Jazzy) instead of Twist (simulators)."),
    ParameterSpec("publish_rate", 20.0, "Minimum command rate [Hz] (twist_mux wants >= 10).",
                  10.0, 100.0),
    ParameterSpec("row_detector_node", "row_detector",
                  "Node whose lane_mode follows this node's lane_mode; relative names resolve "
                  "in this node's namespace (the robot's, e.g. /j100_0000)."),
    ParameterSpec("platform_emergency_stop_topic", "platform/emergency_stop",
                  "The base's own e-stop (std_msgs/Bool, Clearpath twist_mux lock), watched "
                  "like emergency_stop; empty to ignore."),
    ParameterSpec("stop_zeros", 5,
                  "Zero commands sent when a mission stops, before falling silent so other "
                  "cmd_vel publishers take over.", 1, 100),
    ParameterSpec("blocked_after", 1.0,
                  "Standing still this long [s] in front of an obstacle, with a controller "
                  "in charge, is reported as blocked.", 0.1, 60.0),
    ParameterSpec("resume_delay", 1.0,
                  "After the guard stops the rover for an obstacle, every command is held "
                  "at zero until the way straight ahead has been free beyond the stop zone "
                  "at top speed this long [s] (core.obstacle_hold).", 0.0, 30.0),
)
GUARD_PREFIX, SENSOR_PREFIX, VIEW_PREFIX = "guard_", "sensor_", "view_"
MOVING_PREFIX = "moving_obstacle_"
GUARD = dataclass_specs(CollisionGuardConfig, prefix=GUARD_PREFIX)
MOVING = dataclass_specs(MovingObstacleConfig, prefix=MOVING_PREFIX)
SENSOR = dataclass_specs(SensorModelConfig, prefix=SENSOR_PREFIX)
VIEW = dataclass_specs(VisibilityConfig, prefix=VIEW_PREFIX)


def supervisor_config(values: dict[str, Any]) -> SupervisorConfig:
    return build_config(SupervisorConfig, values)


def validate_values(values: dict[str, Any]) -> None:
    supervisor_config(values)
    consistency_limits(values)
    build_config(CollisionGuardConfig, values, prefix=GUARD_PREFIX)
    build_config(MovingObstacleConfig, values, prefix=MOVING_PREFIX)
    build_config(SensorModelConfig, values, prefix=SENSOR_PREFIX)
    build_config(VisibilityConfig, values, prefix=VIEW_PREFIX)


def command_limits(values: dict[str, Any]) -> VelocityLimits:
    return VelocityLimits(float(values["min_linear_speed"]), float(values["max_linear_speed"]),
                         float(values["max_angular_speed"]))


def collision_guard(values: dict[str, Any]) -> CollisionGuard:
    """The guard with the sensor's geometry (body axes) from the mount parameters."""
    body = camera_mount(values).matrix(optical=False)
    sensor = SensorModel(build_config(SensorModelConfig, values, prefix=SENSOR_PREFIX), body)
    return CollisionGuard(build_config(CollisionGuardConfig, values, prefix=GUARD_PREFIX),
                          sensor, build_config(VisibilityConfig, values, prefix=VIEW_PREFIX),
                          build_config(MovingObstacleConfig, values, prefix=MOVING_PREFIX))
