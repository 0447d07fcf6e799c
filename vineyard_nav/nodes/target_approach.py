"""target_approach: drive to a stop pose beside a detected target, hold, then hand back.

Subscribes targets/detections (PointCloud2 from target_detector) and targets/point (any
detector's PointStamped), supervisor/command (the applied command, for dead reckoning once
the target leaves the camera's view), row/lane (to align the stop heading with the row) and
supervisor/mission. Publishes approach/cmd_vel (TwistStamped), approach/state
(idle, approaching, holding, done) and approach/goal (PointStamped) at 20 Hz.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped, PolygonStamped, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from vineyard_nav.core.approach import TargetApproach, TargetApproachConfig
from vineyard_nav.core.cloud_codec import structured_view
from vineyard_nav.core.geometry import Lane
from vineyard_nav.core.targets import TargetDetection
from vineyard_nav.parameters import ROBOT, build_config, dataclass_specs
from vineyard_nav.ros.messages import make_header, make_twist_stamped, polygon_to_lane
from vineyard_nav.ros.node_tools import command_qos, latched_qos, run_node
from vineyard_nav.ros.parameters import ParameterSet

LIMITS = {"maximum_linear_speed": "max_linear_speed",
          "maximum_angular_speed": "max_angular_speed", "safety_margin": "safety_margin"}
SPECS = (*ROBOT, *dataclass_specs(TargetApproachConfig, skip=set(LIMITS)))
APPROACH_MISSION = "traverse_and_approach"


def approach_config(values: dict[str, Any]) -> TargetApproachConfig:
    return build_config(TargetApproachConfig, values, overrides={
        field: float(values[name]) for field, name in LIMITS.items()})


def detections_from_cloud(message: PointCloud2) -> list[TargetDetection]:
    view = structured_view(message).reshape(-1)
    names = view.dtype.names or ()
    detections = []
    for row in view:
        size = tuple(float(row[n]) if n in names else 0.0 for n in ("size_x", "size_y",
                                                                     "size_z"))
        confidence = float(row["confidence"]) if "confidence" in names else 1.0
        detection = TargetDetection((float(row["x"]), float(row["y"]), float(row["z"])), size,
                                    confidence, 0)
        if detection.is_finite():
            detections.append(detection)
    return detections


class TargetApproachNode(Node):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("target_approach", **node_options)
        self.parameters = ParameterSet(self, SPECS, approach_config)
        self.parameters.on_change(lambda values: self._configure(values))
        self.command_publisher = self.create_publisher(TwistStamped, "approach/cmd_vel",
                                                       command_qos())
        self.state_publisher = self.create_publisher(String, "approach/state", command_qos())
        self.goal_publisher = self.create_publisher(PointStamped, "approach/goal", 1)
        self.create_subscription(PointCloud2, "targets/detections", self._on_detections,
                                 command_qos())
        self.create_subscription(PointStamped, "targets/point", self._on_point, command_qos())
        self.create_subscription(TwistStamped, "supervisor/command", self._on_applied,
                                 command_qos())
        self.create_subscription(PolygonStamped, "row/lane", self._on_lane, command_qos())
        self.create_subscription(String, "supervisor/mission", self._on_mission, latched_qos())
        self.pending: list[TargetDetection] = []
        self.applied = (0.0, 0.0)
        self.lane: Lane | None = None
        self.mission = ""
        self.last_state = ""
        self.ticks = 0
        self._configure(self.parameters.values)
        self.create_timer(0.05, self._on_timer)

    def _configure(self, values: dict[str, Any]) -> None:
        self.approach = TargetApproach(approach_config(values))

    def _on_detections(self, message: PointCloud2) -> None:
        try:
            self.pending.extend(detections_from_cloud(message))
        except (ValueError, KeyError) as error:
            self.get_logger().warning(f"bad detections cloud: {error}",
                                      throttle_duration_sec=5.0)

    def _on_point(self, message: PointStamped) -> None:
        if message.header.frame_id not in ("", self.parameters.values["base_frame"]):
            self.get_logger().warning(f"target point in frame '{message.header.frame_id}', "
                                      "expected base_link", throttle_duration_sec=5.0)
            return
        point = message.point
        detection = TargetDetection((point.x, point.y, point.z), (0.0, 0.0, 0.0), 1.0, 0)
        if detection.is_finite():
            self.pending.append(detection)

    def _on_applied(self, message: TwistStamped) -> None:
        linear, angular = message.twist.linear.x, message.twist.angular.z
        if math.isfinite(linear) and math.isfinite(angular):
            self.applied = (linear, angular)

    def _on_lane(self, message: PolygonStamped) -> None:
        try:
            self.lane = polygon_to_lane(message)
        except ValueError:
            self.lane = None

    def _on_mission(self, message: String) -> None:
        if message.data != self.mission and message.data != APPROACH_MISSION:
            self.approach.cancel()
        self.mission = message.data

    def _on_timer(self) -> None:
        detections, self.pending = self.pending, []
        self.ticks += 1
        if self.mission != APPROACH_MISSION:
            detections = []  # never start (or mark visited) a target the mission ignores
            if self.approach.state.value == "idle" and self.ticks % 4:
                return  # nothing to do: report at 5 Hz and leave the CPU to the row follower
        output = self.approach.update(time.monotonic(), detections, self.applied,
                                      lane=self.lane)
        linear, angular = output.command
        if not (math.isfinite(linear) and math.isfinite(angular)):
            linear, angular = 0.0, 0.0
        header = make_header(self.parameters.values["base_frame"],
                             self.get_clock().now().to_msg())
        self.command_publisher.publish(make_twist_stamped(linear, angular, header))
        state = output.state.value
        self.state_publisher.publish(String(data=state))
        if state != self.last_state:
            event = f" ({output.event})" if output.event else ""
            self.get_logger().info(f"approach {self.last_state or 'start'} -> {state}{event}")
            self.last_state = state
        if output.goal is not None and np.all(np.isfinite(output.goal)):
            goal = PointStamped(header=header)
            goal.point.x, goal.point.y = float(output.goal[0]), float(output.goal[1])
            self.goal_publisher.publish(goal)


def main(args: list[str] | None = None) -> None:
    run_node(TargetApproachNode, args)


if __name__ == "__main__":
    main()
