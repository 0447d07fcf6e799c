"""Where the depth sensor sits on the rover: tf2 on a rover that has it, else the camera_*
parameters.

On a rover the URDF (robot_state_publisher) and the camera driver publish the sensor's pose
on /tf_static, and the D455's depth origin is not the centre of its mount: a few centimetres
typed into camera_x/y/z are more than the row-following accuracy target. So with tf2_ros
importable and `use_tf` true, the cloud's own frame (header.frame_id) is looked up in
base_frame. A frame tf2 cannot place is refused, not guessed: falling back to the parameters
would silently drive on a pose tf2 says is wrong, and would flip between two poses whenever
/tf hiccups (the obstacle memory and the row fit jumping by centimetres each time), while a
refused frame makes the row detector report no row and the collision guard's view go stale,
both of which stop the rover visibly. Where tf2_ros cannot be imported (the PyPI wheels) or
`use_tf` is false, the camera_* parameters place the sensor, as they always have.

Clearpath robots publish tf in the robot namespace (/j100_0000/tf, /j100_0000/tf_static):
start the nodes with `-r /tf:=tf -r /tf_static:=tf_static`, as Clearpath's own launch files do.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from geometry_msgs.msg import TransformStamped

from vineyard_nav.core.transforms import (
    OPTICAL_TO_BODY,
    is_optical_frame,
    rotation_from_quaternion,
    rpy_from_rotation,
)
from vineyard_nav.parameters import camera_mount

try:  # apt ROS 2 on a rover; absent from the PyPI wheels
    import tf2_ros
except ImportError:
    tf2_ros = None

TF2_AVAILABLE = tf2_ros is not None
SOURCE_TF2, SOURCE_PARAMETERS = "tf2", "camera_* parameters"


def transform_to_matrix(transform: TransformStamped) -> np.ndarray:
    """The 4x4 matrix taking points of transform.child_frame_id into transform.header.frame_id
    (what tf2's lookup_transform(target, source) returns: source points into target).
    Raises ValueError on a non-finite translation or a degenerate quaternion."""
    translation, rotation = transform.transform.translation, transform.transform.rotation
    offset = (translation.x, translation.y, translation.z)
    if not all(math.isfinite(value) for value in offset):
        raise ValueError("transform has a non-finite translation")
    matrix = np.eye(4)
    matrix[:3, :3] = rotation_from_quaternion(rotation.x, rotation.y, rotation.z, rotation.w)
    matrix[:3, 3] = offset
    return matrix


def body_matrix(sensor_to_base: np.ndarray, frame_id: str) -> np.ndarray:
    """The sensor's body-frame pose (x along its axis, y left, z up), what SensorModel takes,
    from the pose of the frame its points come in (an optical frame is z forward)."""
    if not is_optical_frame(frame_id):
        return sensor_to_base
    body = sensor_to_base.copy()
    body[:3, :3] = sensor_to_base[:3, :3] @ OPTICAL_TO_BODY.T
    return body


def describe(matrix: np.ndarray) -> str:
    """x y z [m] and roll pitch yaw [deg] of a 4x4 transform, for the log."""
    roll, pitch, yaw = (math.degrees(angle) + 0.0 for angle in rpy_from_rotation(matrix[:3, :3]))
    x, y, z = (float(value) for value in matrix[:3, 3])
    return (f"x {x:.3f} y {y:.3f} z {z:.3f} m, roll {roll:.1f} pitch {pitch:.1f} "
            f"yaw {yaw:.1f} deg")


class SensorExtrinsics:
    """The sensor frame's 4x4 transform into base_frame, per frame id, for one node.

    `buffer` is any object with tf2_ros.Buffer's lookup_transform(target_frame, source_frame,
    time, timeout) returning a TransformStamped; by default a tf2_ros Buffer fed by a
    TransformListener on the node, when tf2_ros is importable and use_tf is true.
    """

    def __init__(self, node, values: Mapping[str, Any], buffer: Any = None) -> None:
        self.node = node
        self.buffer = buffer
        self.listener = None
        self.static: dict[str, np.ndarray] = {}  # frame id -> transform from /tf_static
        self.logged: set[tuple[str, str]] = set()  # (source, frame id) already logged
        self.missing_reported = False  # "use_tf without tf2_ros" is said once
        self.mount, self.base_frame = None, ""
        self.configure(values)

    @property
    def source(self) -> str:
        return SOURCE_TF2 if self.use_tf else SOURCE_PARAMETERS

    def configure(self, values: Mapping[str, Any]) -> None:
        """Take new parameter values (the mount, base_frame, use_tf)."""
        mount, base_frame = camera_mount(values), str(values["base_frame"])
        if (mount, base_frame) != (self.mount, self.base_frame):
            # A new pose from the parameters is logged again; another parameter is no news.
            self.logged = {entry for entry in self.logged if entry[0] == SOURCE_TF2}
        self.mount, self.base_frame = mount, base_frame
        wanted = bool(values["use_tf"])
        if wanted and self.buffer is None and TF2_AVAILABLE:
            self.buffer = tf2_ros.Buffer(node=self.node)
            self.listener = tf2_ros.TransformListener(self.buffer, self.node)
        self.use_tf = wanted and self.buffer is not None
        self.static.clear()
        if wanted and not self.use_tf and not self.missing_reported:
            self.missing_reported = True
            self.node.get_logger().warning(
                "use_tf is true but tf2_ros cannot be imported here: the sensor pose comes "
                "from the camera_* parameters")

    def sensor_to_base(self, frame_id: str) -> np.ndarray | None:
        """base_frame <- frame_id, or None when tf2 cannot give it (the frame is refused)."""
        if frame_id == self.base_frame:
            return np.eye(4)
        if not self.use_tf:
            matrix = self.mount.matrix(optical=is_optical_frame(frame_id))
            self._log_once(SOURCE_PARAMETERS, frame_id, matrix)
            return matrix
        cached = self.static.get(frame_id)
        return cached if cached is not None else self._look_up(frame_id)

    def _look_up(self, frame_id: str) -> np.ndarray | None:
        from rclpy.duration import Duration
        from rclpy.time import Time

        try:
            # The latest transform, without waiting: a wait would block the executor that
            # feeds the listener. tf2 raises LookupException, ConnectivityException or
            # ExtrapolationException; any failure means the same here: no trustworthy pose.
            transform = self.buffer.lookup_transform(self.base_frame, frame_id, Time(),
                                                     Duration())
            matrix = transform_to_matrix(transform)
        except Exception as error:  # every failure refuses the frame
            self.node.get_logger().warning(
                f"no transform from '{frame_id}' to '{self.base_frame}' in tf2 "
                f"({type(error).__name__}: {error}); frame refused (use_tf false takes the "
                "camera_* parameters instead)", throttle_duration_sec=5.0)
            return None
        stamp = transform.header.stamp
        if stamp.sec == 0 and stamp.nanosec == 0:
            # tf2 stamps a chain made only of /tf_static links with time zero: it never
            # changes, so it is looked up once.
            self.static[frame_id] = matrix
        self._log_once(SOURCE_TF2, frame_id, matrix)
        return matrix

    def _log_once(self, source: str, frame_id: str, matrix: np.ndarray) -> None:
        if (source, frame_id) in self.logged:
            return
        self.logged.add((source, frame_id))
        # The body pose reads like the camera_* parameters, whatever axes the frame has.
        self.node.get_logger().info(
            f"sensor pose of '{frame_id}' in '{self.base_frame}' from {source}: "
            f"{describe(body_matrix(matrix, frame_id))} (body axes)")
