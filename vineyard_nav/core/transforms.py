"""Camera extrinsics as plain parameters, because tf2 is not available everywhere we run.

The camera body frame follows REP 103 (x forward, y left, z up); the optical frame of a
realsense2_camera cloud is z forward, x right, y down, hence the fixed rotation below.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Rotation taking optical-frame coordinates into the camera body frame.
OPTICAL_TO_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation matrix R = Rz(yaw) @ Ry(pitch) @ Rx(roll), the URDF/ROS convention."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_from_rotation(rotation: np.ndarray) -> tuple[float, float, float]:
    """Inverse of rotation_from_rpy (away from pitch = +-90 degrees)."""
    pitch = float(np.arcsin(np.clip(-rotation[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(rotation[2, 1], rotation[2, 2]))
    yaw = float(np.arctan2(rotation[1, 0], rotation[0, 0]))
    return roll, pitch, yaw


def rotation_from_quaternion(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation matrix of a (normalised here) quaternion, as in geometry_msgs/Quaternion."""
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    if not np.isfinite(norm) or norm < 1e-9:
        raise ValueError("quaternion has zero or non-finite norm")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True, slots=True)
class CameraMount:
    """Pose of the camera body in base_link (metres, radians), e.g. a D455 on a Jackal."""

    x: float = 0.25
    y: float = 0.0
    z: float = 0.45
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    def matrix(self, optical: bool = True) -> np.ndarray:
        """Homogeneous 4x4 transform taking camera points into base_link."""
        return camera_to_base_matrix(
            self.x, self.y, self.z, self.roll, self.pitch, self.yaw, optical=optical
        )


def camera_to_base_matrix(
    x: float,
    y: float,
    z: float,
    roll: float,
    pitch: float,
    yaw: float,
    optical: bool = True,
) -> np.ndarray:
    """4x4 transform from the camera frame (optical or body) into base_link."""
    rotation = rotation_from_rpy(roll, pitch, yaw)
    if optical:
        rotation = rotation @ OPTICAL_TO_BODY
    matrix = np.eye(4)
    matrix[:3, :3] = rotation
    matrix[:3, 3] = (x, y, z)
    return matrix


def is_optical_frame(frame_id: str) -> bool:
    """realsense2_camera and Clearpath name optical frames '*_optical_frame'."""
    return frame_id.endswith("optical_frame")


def transform_points(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to an (N, 3) array; returns float64 (N, 3), C-contiguous."""
    points = np.asarray(points, dtype=np.float64)
    return points @ matrix[:3, :3].T + matrix[:3, 3]
