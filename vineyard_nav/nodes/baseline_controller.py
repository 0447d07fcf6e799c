"""baseline_controller: the naive baseline as a node, camera cloud in, cmd_vel out.

The yardstick for the NMPC stack over DDS: run alone against the simulator (or a rover), it
sees the same camera topic and drives the same cmd_vel, with one Twist per camera frame from
vineyard_nav.core.baseline. It has no supervisor, collision guard or fallback on purpose.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import Twist

from vineyard_nav.core.baseline import BaselineConfig, BaselineController
from vineyard_nav.core.transforms import is_optical_frame
from vineyard_nav.parameters import (
    CAMERA,
    ROBOT,
    ParameterSpec,
    build_config,
    camera_mount,
    dataclass_specs,
)
from vineyard_nav.ros.node_tools import QOS, GraphNode, run_node, stamp_seconds
from vineyard_nav.ros.parameters import ParameterSet
from vineyard_nav.ros.sensor_input import SENSOR_INPUT, SensorFrame, SensorInput

# The speed and its clamp are the robot's, shared with the NMPC through ROBOT.
SHARED = {"linear_speed", "angular_speed_max"}
NODE = (ParameterSpec("cmd_vel_topic", "cmd_vel", "Velocity command output (Twist)."),)
SPECS = (*ROBOT, *CAMERA, *QOS, *SENSOR_INPUT, *dataclass_specs(BaselineConfig, skip=SHARED),
         *NODE)


def baseline_config(values: dict[str, Any]) -> BaselineConfig:
    return build_config(BaselineConfig, values, overrides={
        "linear_speed": float(values["max_linear_speed"]),
        "angular_speed_max": float(values["max_angular_speed"])})


class BaselineControllerNode(GraphNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("baseline_controller", **node_options)
        self.parameters = ParameterSet(self, SPECS, baseline_config)
        self.parameters.on_change(self._configure)
        values = self.parameters.values
        self.command_publisher = self.create_publisher(Twist, values["cmd_vel_topic"], 10)
        self._configure(values)
        self.sensor = SensorInput(self, values, self._on_frame, self._on_reject)
        self.get_logger().info(f"baseline controller on {self.sensor.topic} -> "
                               f"{values['cmd_vel_topic']}")

    def _configure(self, values: dict[str, Any]) -> None:
        self.controller = BaselineController(baseline_config(values))
        mount = camera_mount(values)
        self.transforms = {optical: mount.matrix(optical=optical) for optical in (True, False)}

    def _to_base(self, frame_id: str) -> np.ndarray:
        if frame_id == self.parameters.values["base_frame"]:
            return np.eye(4)
        return self.transforms[is_optical_frame(frame_id)]

    def _on_frame(self, frame: SensorFrame) -> None:
        output = self.controller.step(frame.points, self._to_base(frame.header.frame_id),
                                      stamp_seconds(frame.header.stamp))
        self._publish(*output.command)

    def _on_reject(self, header, reason: str) -> None:
        """A frame that cannot be read is a frame with no plants: stop."""
        self.get_logger().warning(f"frame refused: {reason}", throttle_duration_sec=2.0)
        self._publish(0.0, 0.0)

    def _publish(self, linear: float, angular: float) -> None:
        message = Twist()
        message.linear.x, message.angular.z = float(linear), float(angular)
        self.command_publisher.publish(message)


def main(args: list[str] | None = None) -> None:
    run_node(BaselineControllerNode, args)


if __name__ == "__main__":
    main()
