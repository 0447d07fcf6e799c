"""Conversions between the core's numpy/dataclass world and standard ROS messages.

Needs the message packages but not rclpy, so bag tools can use it without a running graph.
The lane travels as a geometry_msgs/PolygonStamped corridor of four vertices:
left(x_near), left(x_far), right(x_far), right(x_near); an empty polygon means "no lane".
"""

from __future__ import annotations

import array
import math
from collections.abc import Mapping

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point32, PolygonStamped, Twist, TwistStamped
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header

from vineyard_nav.core.cloud_codec import pack_points, pack_rgb
from vineyard_nav.core.geometry import Lane, Line

LANE_X_NEAR = 0.0
LANE_X_FAR = 4.0


def make_header(frame_id: str, stamp: Time | None = None) -> Header:
    header = Header()
    header.frame_id = frame_id
    if stamp is not None:
        header.stamp = stamp
    return header


def columns_to_cloud(
    columns: Mapping[str, np.ndarray], header: Header, height: int = 1
) -> PointCloud2:
    """A PointCloud2 from named 1-D columns; height > 1 makes an organised cloud."""
    fields, point_step, records = pack_points(columns)
    count = records.size // point_step if point_step else 0
    if height < 1 or count % height:
        raise ValueError(f"{count} points do not fill {height} rows")
    message = PointCloud2()
    message.header = header
    message.height = height if count else 1
    message.width = count // height if count else 0
    message.fields = [
        PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
        for f in fields
    ]
    message.is_bigendian = False
    message.point_step = point_step
    message.row_step = point_step * message.width
    message.is_dense = all(
        np.isfinite(values).all()
        for values in columns.values()
        if np.issubdtype(np.asarray(values).dtype, np.floating)
    )
    # An array.array is copied into the message in C; a bytes object goes through a slow path.
    message.data = array.array("B", records.tobytes())
    return message


def points_to_cloud(
    xyz: np.ndarray, header: Header, rgb: np.ndarray | None = None
) -> PointCloud2:
    """x, y, z float32 (plus rgb packed as a float32, the realsense2_camera layout)."""
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    columns = {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}
    if rgb is not None:
        columns["rgb"] = pack_rgb(np.asarray(rgb).reshape(-1, 3))
    return columns_to_cloud(columns, header)


def lane_to_polygon(lane: Lane | None, header: Header, x_near: float = LANE_X_NEAR,
                    x_far: float = LANE_X_FAR) -> PolygonStamped:
    message = PolygonStamped()
    message.header = header
    if lane is None:
        return message
    vertices = (
        (x_near, lane.left.y_at(x_near)),
        (x_far, lane.left.y_at(x_far)),
        (x_far, lane.right.y_at(x_far)),
        (x_near, lane.right.y_at(x_near)),
    )
    message.polygon.points = [Point32(x=float(x), y=float(y), z=0.0) for x, y in vertices]
    return message


def polygon_extent(message: PolygonStamped) -> tuple[float, float] | None:
    """The x span of a corridor polygon: the stretch of row its lines were fitted on."""
    points = message.polygon.points
    if len(points) != 4:
        return None
    xs = [p.x for p in points]
    return (min(xs), max(xs)) if all(math.isfinite(x) for x in xs) else None


def polygon_to_lane(message: PolygonStamped) -> Lane | None:
    """Inverse of lane_to_polygon; None for an empty polygon. ValueError when malformed."""
    points = message.polygon.points
    if len(points) == 0:
        return None
    if len(points) != 4:
        raise ValueError(f"lane polygon must have 0 or 4 vertices, got {len(points)}")
    coordinates = [(p.x, p.y) for p in points]
    if not all(math.isfinite(c) for xy in coordinates for c in xy):
        raise ValueError("lane polygon has a non-finite vertex")
    (x0, yl0), (x1, yl1), (x2, yr1), (x3, yr0) = coordinates
    if abs(x1 - x0) < 1e-6 or abs(x2 - x3) < 1e-6:
        raise ValueError("lane polygon vertices do not span a length along x")
    left_slope = (yl1 - yl0) / (x1 - x0)
    right_slope = (yr1 - yr0) / (x2 - x3)
    left = Line(left_slope, yl0 - left_slope * x0)
    right = Line(right_slope, yr0 - right_slope * x3)
    return Lane(left, right)


def make_twist(linear: float, angular: float) -> Twist:
    twist = Twist()
    twist.linear.x = float(linear)
    twist.angular.z = float(angular)
    return twist


def make_twist_stamped(linear: float, angular: float, header: Header) -> TwistStamped:
    message = TwistStamped()
    message.header = header
    message.twist = make_twist(linear, angular)
    return message


_REALSENSE_DTYPE = np.dtype({"names": ["x", "y", "z", "rgb"], "formats": ["<f4"] * 4,
                             "offsets": [0, 4, 8, 16], "itemsize": 20})


def realsense_cloud(xyz: np.ndarray, rgb: np.ndarray | None, header: Header,
                    height: int = 1) -> PointCloud2:
    """The realsense2_camera layout exactly: x y z at 0/4/8, rgb float32 at 16, step 20.

    height > 1 is its pointcloud.ordered_pc layout: one point per pixel, not dense."""
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    records = np.zeros(len(xyz), dtype=_REALSENSE_DTYPE)
    records["x"], records["y"], records["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if rgb is not None:
        records["rgb"] = pack_rgb(np.asarray(rgb).reshape(-1, 3))
    message = PointCloud2()
    message.header = header
    if height < 1 or len(xyz) % height:
        raise ValueError(f"{len(xyz)} points do not fill {height} rows")
    message.height, message.width = height, len(xyz) // height
    message.fields = [PointField(name=name, offset=offset, datatype=PointField.FLOAT32, count=1)
                      for name, offset in (("x", 0), ("y", 4), ("z", 8), ("rgb", 16))]
    message.is_bigendian = False
    message.point_step, message.row_step = 20, 20 * message.width
    message.is_dense = height == 1
    message.data = array.array("B", records.tobytes())
    return message
