"""Depth image plus pinhole intrinsics into points: a D455 depth frame is eight times smaller
than its cloud on the wire, and back-projecting it in numpy costs about a millisecond.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

_DEPTH_ENCODINGS = {"16UC1": (np.dtype("<u2"), 0.001), "mono16": (np.dtype("<u2"), 0.001),
                    "32FC1": (np.dtype("<f4"), 1.0)}


@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Pinhole parameters from sensor_msgs/CameraInfo.k (row-major 3x3)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_camera_info(cls, info: Any) -> Intrinsics:
        k = np.asarray(info.k, dtype=np.float64).reshape(-1)
        if k.size != 9:
            raise ValueError(f"CameraInfo.k must have 9 entries, got {k.size}")
        intrinsics = cls(float(k[0]), float(k[4]), float(k[2]), float(k[5]),
                         int(info.width), int(info.height))
        intrinsics.validate()
        return intrinsics

    def validate(self) -> None:
        values = (self.fx, self.fy, self.cx, self.cy)
        if not all(np.isfinite(values)) or self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"invalid pinhole intrinsics fx={self.fx} fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"invalid image size {self.width}x{self.height}")

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def depth_image_metres(message: Any) -> np.ndarray:
    """A sensor_msgs/Image of depth (16UC1 in mm or 32FC1 in m) as float32 metres."""
    encoding = str(message.encoding)
    if encoding not in _DEPTH_ENCODINGS:
        raise ValueError(f"unsupported depth encoding '{encoding}' (16UC1, mono16 or 32FC1)")
    if bool(message.is_bigendian):
        raise ValueError("big-endian depth images are not supported")
    dtype, scale = _DEPTH_ENCODINGS[encoding]
    width, height, step = int(message.width), int(message.height), int(message.step)
    if step < width * dtype.itemsize:
        raise ValueError(f"step {step} is smaller than width {width} x {dtype.itemsize} bytes")
    buffer = memoryview(message.data).cast("B") if len(message.data) else b""
    if len(buffer) != step * height:
        raise ValueError(f"data length {len(buffer)} does not match height {height} x step {step}")
    if width * height == 0:
        return np.zeros((height, width), dtype=np.float32)
    raw = np.ndarray((height, width), dtype=dtype, buffer=buffer, strides=(step, dtype.itemsize))
    return raw.astype(np.float32) * np.float32(scale) if scale != 1.0 else raw.astype(np.float32)


class DepthProjector:
    """Back-projects depth images of one size; the per-pixel rays are computed once."""

    def __init__(self, intrinsics: Intrinsics, min_range: float = 0.1, max_range: float = 10.0,
                 stride: int = 1) -> None:
        intrinsics.validate()
        if stride < 1:
            raise ValueError(f"stride must be at least 1, got {stride}")
        self.intrinsics = intrinsics
        self.min_range, self.max_range, self.stride = min_range, max_range, stride
        columns = (np.arange(0, intrinsics.width, stride) - intrinsics.cx) / intrinsics.fx
        rows = (np.arange(0, intrinsics.height, stride) - intrinsics.cy) / intrinsics.fy
        self._ray_x = np.broadcast_to(columns[None, :], (rows.size, columns.size)).astype(
            np.float32)
        self._ray_y = np.broadcast_to(rows[:, None], (rows.size, columns.size)).astype(
            np.float32)

    def points(self, depth_metres: np.ndarray) -> np.ndarray:
        """(N, 3) float32 optical-frame points of the valid pixels (finite, in range)."""
        expected = (self.intrinsics.height, self.intrinsics.width)
        if depth_metres.shape != expected:
            raise ValueError(f"depth image is {depth_metres.shape}, CameraInfo says {expected}")
        depth = depth_metres[:: self.stride, :: self.stride]
        valid = np.isfinite(depth) & (depth > self.min_range) & (depth < self.max_range)
        z = depth[valid]
        return np.stack((self._ray_x[valid] * z, self._ray_y[valid] * z, z), axis=1)


def origin_free(points: np.ndarray) -> np.ndarray | None:
    """The mask of the points other than (0, 0, 0), or None when there is none to drop.

    realsense2_camera's organised cloud (pointcloud.ordered_pc) keeps one point per pixel and
    marks pixels without depth by the sensor origin, which no real return can be; dropping
    them keeps the valid-point counts of the blind-view check honest.
    """
    if len(points) == 0:
        return None
    origin = (points[:, 0] == 0) & (points[:, 1] == 0) & (points[:, 2] == 0)
    return ~origin if origin.any() else None


def without_origin_points(points: np.ndarray) -> np.ndarray:
    """The points other than (0, 0, 0) (see origin_free)."""
    keep = origin_free(points)
    return points if keep is None else points[keep]
