"""The simulator node's outgoing messages, built from the simulation's plain results.

Kept apart from the node so each layout (the realsense2_camera cloud, its depth image and
CameraInfo, the velodyne driver's cloud, a Clearpath base's odometry) is one small function
that tests can call without spinning a graph.
"""

from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import Header

from vineyard_nav.ros.messages import columns_to_cloud, make_header
from vineyard_nav.sim.camera import CameraFrame
from vineyard_nav.sim.lidar import LidarScan
from vineyard_nav.sim.odometry import OdometrySample

ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
LIDAR_FRAME = "velodyne"


def odometry_message(sample: OdometrySample, stamp: Time, corrupt: bool = False) -> Odometry:
    """nav_msgs/Odometry as platform/odom/filtered carries it: pose in odom, twist in
    base_link; corrupt puts NaN in every pose and twist value (a failing driver's output)."""
    message = Odometry()
    message.header = make_header(ODOM_FRAME, stamp)
    message.child_frame_id = BASE_FRAME
    pose, twist = message.pose.pose, message.twist.twist
    if corrupt:
        nan = math.nan
        pose.position.x = pose.position.y = pose.position.z = nan
        pose.orientation.x = pose.orientation.y = pose.orientation.z = nan
        pose.orientation.w = nan
        twist.linear.x = twist.linear.y = twist.linear.z = nan
        twist.angular.x = twist.angular.y = twist.angular.z = nan
    else:
        pose.position.x, pose.position.y = sample.x, sample.y
        pose.orientation.z = math.sin(sample.yaw / 2.0)
        pose.orientation.w = math.cos(sample.yaw / 2.0)
        twist.linear.x, twist.angular.z = sample.linear, sample.angular
    message.pose.covariance = array.array("d", sample.pose_covariance)
    message.twist.covariance = array.array("d", sample.twist_covariance)
    return message


def camera_info(frame: CameraFrame, header: Header, height: int, width: int) -> CameraInfo:
    info = CameraInfo(header=header)
    info.height, info.width = height, width
    info.distortion_model = "plumb_bob"
    info.d = [0.0] * 5
    info.k = [float(v) for v in frame.intrinsics.reshape(-1)]
    info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    k = frame.intrinsics
    info.p = [float(v) for v in (k[0, 0], 0.0, k[0, 2], 0.0, 0.0, k[1, 1], k[1, 2], 0.0,
                                 0.0, 0.0, 1.0, 0.0)]
    return info


def depth_image(frame: CameraFrame, header: Header) -> Image:
    """16UC1 millimetres, 0 where there is no depth (the D455's depth stream)."""
    depth = frame.depth_image
    image = Image(header=header, height=depth.shape[0], width=depth.shape[1],
                  encoding="16UC1", is_bigendian=False, step=depth.shape[1] * 2)
    image.data = array.array("B", depth.astype("<u2").tobytes())
    return image


def lidar_cloud(scan: LidarScan, header: Header) -> PointCloud2:
    """The velodyne driver's organised cloud: rings x columns, NaN where no return."""
    columns = {name: np.asarray(getattr(scan, name)).reshape(-1) for name in (
        "x", "y", "z", "intensity", "ring", "time")}
    return columns_to_cloud(columns, header, height=np.asarray(scan.x).shape[0])
