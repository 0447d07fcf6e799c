"""The recorder's sensor messages, in the layouts and on the topics the rover's drivers use.

realsense2_camera publishes the depth stream raw (16UC1 millimetres) and, through
image_transport, as compressedDepth; with `align_depth.enable` it also publishes the depth
re-projected into the colour camera (aligned_depth_to_color) with that camera's CameraInfo;
with `pointcloud.ordered_pc` its cloud keeps one point per pixel, NaN where there is no depth.
The simulator renders one pinhole view, so the colour camera is given the depth camera's
pose and intrinsics: aligned depth differs from raw depth by its topics and frame only.
"""

from __future__ import annotations

import array

import numpy as np
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2

from vineyard_nav.core.compressed_depth import encode_compressed_depth
from vineyard_nav.ros.messages import columns_to_cloud, make_header, realsense_cloud
from vineyard_nav.sim.camera import CameraFrame
from vineyard_nav.sim.lidar import LidarScan

CLOUD_TOPIC = "/camera/camera/depth/color/points"
DEPTH_TOPIC = "/camera/camera/depth/image_rect_raw"
INFO_TOPIC = "/camera/camera/depth/camera_info"
COMPRESSED_DEPTH_TOPIC = DEPTH_TOPIC + "/compressedDepth"
ALIGNED_DEPTH_TOPIC = "/camera/camera/aligned_depth_to_color/image_raw"
ALIGNED_INFO_TOPIC = "/camera/camera/aligned_depth_to_color/camera_info"
LIDAR_TOPIC = "/velodyne_points"
OPTICAL_FRAME = "camera_depth_optical_frame"
COLOUR_OPTICAL_FRAME = "camera_color_optical_frame"
LIDAR_FRAME = "velodyne"


def stamped(header, nanoseconds: int):
    header.stamp.sec, header.stamp.nanosec = divmod(int(nanoseconds), 10**9)
    return header


def camera_info(frame: CameraFrame, header) -> CameraInfo:
    """The pinhole CameraInfo of the frame's image, no distortion (the D455 reports none)."""
    height, width = frame.depth_image.shape
    k = frame.intrinsics
    info = CameraInfo(header=header, height=height, width=width,
                      distortion_model="plumb_bob")
    info.d = [0.0] * 5
    info.k = [float(v) for v in k.reshape(-1)]
    info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    info.p = [k[0, 0], 0.0, k[0, 2], 0.0, 0.0, k[1, 1], k[1, 2], 0.0, 0.0, 0.0, 1.0, 0.0]
    return info


def depth_messages(frame: CameraFrame, nanoseconds: int,
                   frame_id: str = OPTICAL_FRAME) -> tuple[Image, CameraInfo]:
    """realsense2_camera's depth stream: 16UC1 millimetres plus its CameraInfo."""
    depth = np.ascontiguousarray(frame.depth_image, dtype=np.uint16)
    height, width = depth.shape
    header = stamped(make_header(frame_id), nanoseconds)
    image = Image(header=header, height=height, width=width, encoding="16UC1",
                  is_bigendian=0, step=2 * width)
    image.data = array.array("B", depth.tobytes())
    return image, camera_info(frame, header)


def compressed_depth_messages(frame: CameraFrame, nanoseconds: int,
                              encoding: str = "16UC1") -> tuple[CompressedImage, CameraInfo]:
    """The depth stream as image_transport's compressedDepth publisher sends it."""
    header = stamped(make_header(OPTICAL_FRAME), nanoseconds)
    depth = frame.depth_image
    if encoding == "32FC1":
        depth = np.where(depth > 0, depth * np.float32(0.001), np.nan).astype(np.float32)
    format_text, data = encode_compressed_depth(depth, encoding)
    message = CompressedImage(header=header, format=format_text)
    message.data = array.array("B", data)
    return message, camera_info(frame, header)


def ordered_cloud(frame: CameraFrame, nanoseconds: int) -> PointCloud2:
    """pointcloud.ordered_pc: height x width points in the realsense layout, NaN (x, y and z)
    at pixels without depth, is_dense false."""
    height, width = frame.depth_image.shape
    xyz = np.full((height * width, 3), np.nan, dtype=np.float32)
    xyz[frame.pixel_index] = frame.points
    rgb = np.zeros((height * width, 3), dtype=np.uint8)
    rgb[frame.pixel_index] = frame.rgb
    message = realsense_cloud(xyz, rgb, stamped(make_header(OPTICAL_FRAME), nanoseconds))
    message.height, message.width = height, width
    message.row_step = message.point_step * width
    message.is_dense = False
    return message


def velodyne_cloud(scan: LidarScan, nanoseconds: int) -> PointCloud2:
    """The velodyne driver's organised layout: x y z intensity (f4), ring (u2), time (f4)."""
    columns = {"x": scan.x.ravel(), "y": scan.y.ravel(), "z": scan.z.ravel(),
               "intensity": scan.intensity.ravel(), "ring": scan.ring.ravel(),
               "time": scan.time.ravel()}
    return columns_to_cloud(columns, stamped(make_header(LIDAR_FRAME), nanoseconds),
                            height=scan.x.shape[0])
