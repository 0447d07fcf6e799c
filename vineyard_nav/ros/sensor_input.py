"""The depth sensor's frames as points: a PointCloud2, or a depth image with its CameraInfo
(raw, or image_transport's compressedDepth as most field bags hold it).

The row detector and the supervisor's collision guard both read the raw sensor, each on its
own subscription (so neither depends on the other being alive), and both need the same
decoding, the same refusal of bad frames and the same counts for the blind-view check. A
frame that cannot be decoded is handed to `on_reject` with the reason, never raised.

A PointCloud2 arrives as its serialised CDR bytes (raw subscription) and is read in place
(`cloud_message`): rclpy's own deserialisation copies a 7 MB 848x480 cloud twice and builds
a Python array of it in every subscriber, about 10 ms a frame, for the few points each
consumer reads at its stride.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2
from std_msgs.msg import Header

from vineyard_nav.core.cloud_codec import decode_cloud
from vineyard_nav.core.compressed_depth import decode_compressed_depth
from vineyard_nav.core.depth import (
    DepthProjector,
    Intrinsics,
    depth_image_metres,
    origin_free,
)
from vineyard_nav.core.pixel_stride import (
    FITTER_PIXELS,
    MAX_STRIDE,
    pixel_stride,
    point_stride,
    strided_pixels,
)
from vineyard_nav.parameters import ParameterSpec
from vineyard_nav.ros.node_tools import external_subscription_events, sensor_qos
from vineyard_nav.tools.bags.cloud_cdr import parse_pointcloud2


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """One frame's valid points (N, 3) in the frame of `header` (optical or body)."""

    header: Any
    points: np.ndarray
    # PCL-packed rgb per point (clouds with an rgb field, when asked for), else None.
    colours: np.ndarray | None
    # Pixels of an organised frame (depth image, ordered cloud), None for an unorganised one.
    pixels: int | None
    # rclpy's message info (DDS source timestamp), or an empty dict.
    info: dict


# The `input` parameter's choices: what each reads.
INPUTS = ("cloud", "depth", "compressed_depth")

# The parameters of every node that reads the raw sensor (with the QOS ones of node_tools).
SENSOR_INPUT = (
    ParameterSpec("input", "cloud", "Camera input: the PointCloud2, or depth image + CameraInfo "
                  "(raw Image, or image_transport's compressedDepth CompressedImage).",
                  choices=INPUTS),
    ParameterSpec("cloud_topic", "/camera/camera/depth/color/points", "PointCloud2 input."),
    ParameterSpec("depth_topic", "/camera/camera/depth/image_rect_raw", "Depth image input."),
    ParameterSpec("compressed_depth_topic",
                  "/camera/camera/depth/image_rect_raw/compressedDepth",
                  "compressedDepth CompressedImage input (16UC1 or 32FC1, png)."),
    ParameterSpec("camera_info_topic", "/camera/camera/depth/camera_info",
                  "CameraInfo of the depth image."),
    ParameterSpec("depth_stride", 0,
                  "Read every n-th pixel of each row and column of a depth image or an "
                  "organised cloud, every n*n-th point of an unorganised one (1 = all); 0 "
                  "derives it from the size: the row detector reads 848x480 as the 424x240 "
                  "it is tuned on, the collision guard down to guard_max_points.",
                  0, MAX_STRIDE),
)


def cloud_message(raw: bytes | PointCloud2) -> Any:
    """A PointCloud2 from its CDR bytes, its data a zero-copy view into them and its header
    a std_msgs/Header; a layout the fixed-offset reader does not take (big-endian CDR, a
    truncated message) goes through rclpy's deserialisation, which names what is wrong. A
    message already deserialised is returned as it is."""
    if not isinstance(raw, (bytes, bytearray, memoryview)):
        return raw
    cloud = parse_pointcloud2(raw)
    if cloud is None:
        return deserialize_message(bytes(raw), PointCloud2)
    stamp = cloud.header.stamp
    return replace(cloud, header=Header(
        stamp=Time(sec=stamp.sec, nanosec=stamp.nanosec), frame_id=cloud.header.frame_id))


class SensorInput:
    """One subscription (two for depth: the image and its CameraInfo) on a node.

    values: the node's parameters; reads input, cloud_topic, depth_topic,
    compressed_depth_topic (for input compressed_depth), camera_info_topic, depth_stride,
    qos_reliability and qos_depth. budget: the pixels the consumer needs of a frame, from
    which a depth_stride of 0 is derived (core.pixel_stride). admit: given a frame's header
    before it is decoded, False skips it (the collision guard at a camera faster than it
    needs, core.guard_frame_rate); None takes every frame.
    """

    def __init__(self, node, values: dict[str, Any], on_frame: Callable[[SensorFrame], None],
                 on_reject: Callable[[Any, str], None], colour: bool = False,
                 callback_group=None, budget: int = FITTER_PIXELS,
                 admit: Callable[[Any], bool] | None = None) -> None:
        self.node = node
        self.on_frame = on_frame
        self.on_reject = on_reject
        self.colour = colour
        self.kind = values["input"]
        self.configured_stride = int(values.get("depth_stride", 0))
        self.budget = int(budget)
        self.admit = admit
        self.stride = max(self.configured_stride, 1)  # the depth image's, set by CameraInfo
        self.camera_info: Intrinsics | None = None
        self.projector: DepthProjector | None = None
        if self.kind not in INPUTS:
            raise ValueError(f"input must be one of {', '.join(INPUTS)}, got '{self.kind}'")
        qos = sensor_qos(values["qos_reliability"], values["qos_depth"])
        message_type, topic_parameter, callback = {
            "cloud": (PointCloud2, "cloud_topic", self._on_cloud),
            "depth": (Image, "depth_topic", self._on_depth),
            "compressed_depth": (CompressedImage, "compressed_depth_topic",
                                 self._on_compressed_depth),
        }[self.kind]
        self.topic = values[topic_parameter]
        node.create_subscription(message_type, self.topic, callback, qos,
                                 event_callbacks=external_subscription_events(),
                                 callback_group=callback_group, raw=self.kind == "cloud")
        if self.kind != "cloud":
            node.create_subscription(CameraInfo, values["camera_info_topic"],
                                     self._on_camera_info, qos,
                                     event_callbacks=external_subscription_events(),
                                     callback_group=callback_group)

    def _on_cloud(self, raw: bytes | PointCloud2, info: dict) -> None:
        try:
            message = cloud_message(raw)
        except Exception as error:  # rclpy's deserialiser on bytes it cannot read
            self.on_reject(Header(), f"malformed cloud: {error}")
            return
        if self.admit is not None and not self.admit(message.header):
            return
        try:
            width, height = int(message.width), int(message.height)
            stride = (pixel_stride(width, height, self.budget, self.configured_stride)
                      if height > 1 else
                      point_stride(width, self.budget, self.configured_stride))
            cloud = decode_cloud(message, packed_colour=self.colour, stride=stride)
        except ValueError as error:
            self.on_reject(message.header, f"malformed cloud: {error}")
            return
        pixels = cloud.total_points if cloud.organised else None
        points, colours = cloud.xyz, cloud.packed_rgb
        keep = origin_free(points)  # an ordered RealSense cloud's pixels without depth
        if keep is not None:
            points = points[keep]
            colours = colours[keep] if colours is not None else None
        self.on_frame(SensorFrame(message.header, points, colours, pixels,
                                  info if isinstance(info, dict) else {}))

    def _on_camera_info(self, message: CameraInfo) -> None:
        try:
            intrinsics = Intrinsics.from_camera_info(message)
        except ValueError as error:
            self.node.get_logger().warning(f"bad CameraInfo: {error}",
                                           throttle_duration_sec=5.0)
            return
        if intrinsics != self.camera_info:
            self.camera_info = intrinsics
            self.stride = pixel_stride(intrinsics.width, intrinsics.height, self.budget,
                                       self.configured_stride)
            self.projector = DepthProjector(intrinsics, stride=self.stride)

    def _on_depth(self, message: Image, info: dict) -> None:
        self._depth_frame(message, info, depth_image_metres, "depth image")

    def _on_compressed_depth(self, message: CompressedImage, info: dict) -> None:
        self._depth_frame(message, info, lambda m: decode_compressed_depth(m)[0],
                          "compressed depth image")

    def _depth_frame(self, message: Any, info: dict, metres: Callable[[Any], np.ndarray],
                     what: str) -> None:
        """Decode (cheap next to the fit) and back-project one depth frame of either kind."""
        if self.projector is None:
            self.on_reject(message.header, f"no CameraInfo received yet for the {what}")
            return
        if self.admit is not None and not self.admit(message.header):
            return
        try:
            points = self.projector.points(metres(message))
        except ValueError as error:
            self.on_reject(message.header, f"malformed {what}: {error}")
            return
        intrinsics = self.projector.intrinsics
        pixels = strided_pixels(intrinsics.width, intrinsics.height, self.stride)
        self.on_frame(SensorFrame(message.header, points, None, pixels,
                                  info if isinstance(info, dict) else {}))
