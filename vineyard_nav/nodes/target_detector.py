"""target_detector: coloured camera cloud in, fruit-box-like target positions out.

Publishes targets/detections (sensor_msgs/PointCloud2 in base_link, one point per target
with fields x, y, z, confidence, size_x, size_y, size_z) and targets/point
(geometry_msgs/PointStamped of the most confident target). Another detector can replace
this node by publishing either topic; a bare PointStamped counts as confidence 1.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from vineyard_nav.core.cloud_codec import decode_cloud
from vineyard_nav.core.targets import TargetDetection, TargetDetector, TargetDetectorConfig
from vineyard_nav.parameters import (
    CAMERA,
    ROBOT,
    ParameterSpec,
    build_config,
    dataclass_specs,
)
from vineyard_nav.ros.extrinsics import SensorExtrinsics
from vineyard_nav.ros.messages import columns_to_cloud, make_header
from vineyard_nav.ros.node_tools import (
    QOS,
    GraphNode,
    command_qos,
    external_subscription_events,
    latched_qos,
    run_node,
    sensor_qos,
)
from vineyard_nav.ros.parameters import ParameterSet
from vineyard_nav.ros.sensor_input import cloud_message

NODE = (
    ParameterSpec("cloud_topic", "/camera/camera/depth/color/points",
                  "Coloured PointCloud2 input (needs an rgb field)."),
    ParameterSpec("process_every", 1, "Run the detector on every n-th frame.", 1, 30),
    ParameterSpec("always_detect", False,
                  "Detect in every mission; by default only while the supervisor's mission "
                  "includes approaching targets, to leave the CPU to the row follower."),
)
SPECS = (*ROBOT, *CAMERA, *QOS, *dataclass_specs(TargetDetectorConfig), *NODE)


def detector_config(values: dict[str, Any],
                    viewpoint: tuple[float, float] | None = None) -> TargetDetectorConfig:
    """The detector's config; viewpoint is the sensor's (x, y) in base_link (from tf2),
    else the camera_* mount's."""
    if viewpoint is None:
        viewpoint = (float(values["camera_x"]), float(values["camera_y"]))
    return build_config(TargetDetectorConfig, values, overrides={"viewpoint": viewpoint})


def detections_cloud(detections: list[TargetDetection], header) -> PointCloud2:
    rows = np.array([(*d.position, d.confidence, *d.size) for d in detections],
                    dtype=np.float32).reshape(-1, 7)
    names = ("x", "y", "z", "confidence", "size_x", "size_y", "size_z")
    return columns_to_cloud({name: rows[:, i] for i, name in enumerate(names)}, header)


class TargetDetectorNode(GraphNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("target_detector", **node_options)
        self.parameters = ParameterSet(self, SPECS, detector_config)
        self.parameters.on_change(self._configure)
        self.parameters.on_change(lambda _: self._update_subscription())
        values = self.parameters.values
        self.detections_publisher = self.create_publisher(PointCloud2, "targets/detections",
                                                          command_qos())
        self.point_publisher = self.create_publisher(PointStamped, "targets/point",
                                                     command_qos())
        self.frames = 0
        self.mission = ""
        # Subscribed only while detecting: a paused detector that still took every cloud
        # would deserialise megabytes per frame for nothing, on the CPU the row fitter needs.
        self.cloud_subscription = None
        self.extrinsics = SensorExtrinsics(self, values)
        self._configure(values)
        self.create_subscription(String, "supervisor/mission", self._on_mission, latched_qos())
        self._update_subscription()

    def _update_subscription(self) -> None:
        active = self._active(self.mission)
        if active and self.cloud_subscription is None:
            values = self.parameters.values
            # Raw: a frame skipped by process_every costs a copy of its bytes, not a
            # deserialisation (ros.sensor_input.cloud_message).
            self.cloud_subscription = self.create_subscription(
                PointCloud2, values["cloud_topic"], self._on_cloud,
                sensor_qos(values["qos_reliability"], values["qos_depth"]),
                event_callbacks=external_subscription_events(), raw=True)
        elif not active and self.cloud_subscription is not None:
            self.destroy_subscription(self.cloud_subscription)
            self.cloud_subscription = None

    def _configure(self, values: dict[str, Any]) -> None:
        self.extrinsics.configure(values)
        self.detector = TargetDetector(detector_config(values))

    def _sensor_to_base(self, frame_id: str) -> np.ndarray | None:
        """The frame's transform into base_frame (None: refused); the detector's viewpoint
        follows the sensor's position when tf2 places it elsewhere than the parameters."""
        matrix = self.extrinsics.sensor_to_base(frame_id)
        if matrix is None or frame_id == self.parameters.values["base_frame"]:
            return matrix
        viewpoint = (float(matrix[0, 3]), float(matrix[1, 3]))
        if not np.allclose(viewpoint, self.detector.config.viewpoint, atol=1e-3):
            self.detector = TargetDetector(detector_config(self.parameters.values, viewpoint))
        return matrix

    def _on_mission(self, message: String) -> None:
        if message.data != self.mission:
            self.get_logger().info(f"mission {message.data}: detection "
                                   f"{'on' if self._active(message.data) else 'paused'}")
        self.mission = message.data
        self._update_subscription()

    def _active(self, mission: str) -> bool:
        return self.parameters.values["always_detect"] or mission == "traverse_and_approach"

    def _on_cloud(self, raw: bytes | PointCloud2) -> None:
        if not self._active(self.mission):
            return
        self.frames += 1
        if self.frames % self.parameters.values["process_every"]:
            return
        try:
            message = cloud_message(raw)
            cloud = decode_cloud(message, with_colour=True)
        except Exception as error:  # ValueError, or rclpy's deserialiser on bad bytes
            self.get_logger().warning(f"malformed cloud: {error}", throttle_duration_sec=5.0)
            return
        if cloud.rgb is None:
            self.get_logger().warning("cloud has no rgb field: no targets can be detected",
                                      throttle_duration_sec=10.0)
            return
        base_frame = self.parameters.values["base_frame"]
        sensor_to_base = self._sensor_to_base(message.header.frame_id)
        if sensor_to_base is None:
            return  # refused: the extrinsics logged why
        if message.header.frame_id == base_frame:
            sensor_to_base = None
        try:
            detections = self.detector.detect_in_cloud(cloud.xyz, cloud.rgb, sensor_to_base)
        except ValueError as error:
            self.get_logger().warning(f"target detection failed: {error}",
                                      throttle_duration_sec=5.0)
            return
        header = make_header(base_frame, message.header.stamp)
        self.detections_publisher.publish(detections_cloud(detections, header))
        if detections:
            best = PointStamped(header=header)
            best.point.x, best.point.y, best.point.z = (float(v) for v in
                                                        detections[0].position)
            self.point_publisher.publish(best)


def main(args: list[str] | None = None) -> None:
    run_node(TargetDetectorNode, args)


if __name__ == "__main__":
    main()
