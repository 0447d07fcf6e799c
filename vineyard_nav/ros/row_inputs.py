"""Collect the row detector's lane, borders and obstacles of one camera frame.

The three arrive on separate topics with the frame's stamp; DDS does not order messages
across topics, so a controller acts once all three of a stamp are in (message_filters is
not available from PyPI, and an exact-stamp match is all we need).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PolygonStamped
from sensor_msgs.msg import PointCloud2

from vineyard_nav.core.cloud_codec import decode_cloud
from vineyard_nav.core.geometry import Lane
from vineyard_nav.ros.messages import polygon_extent, polygon_to_lane
from vineyard_nav.ros.node_tools import command_qos

_PARTS = ("lane", "borders", "obstacles")


@dataclass(frozen=True, slots=True)
class RowFrame:
    stamp: tuple[int, int]  # (sec, nanosec) of the camera frame
    lane: Lane | None
    borders: Lane | None
    obstacles: np.ndarray  # (M, 2) in base_link
    problem: str | None  # why the frame cannot be used, or None
    seen_length: float | None = None  # x span of the lane polygon [m]


def subscribe_row_frames(node, on_frame: Callable[[RowFrame], None]) -> RowFrameAssembler:
    """Subscribe row/lane, row/borders and row/obstacles; call on_frame per joined stamp."""
    assembler = RowFrameAssembler()

    def on_part(part: str, message: PolygonStamped | PointCloud2) -> None:
        frame = assembler.add(part, message)
        if frame is not None:
            on_frame(frame)

    for part, kind in (("lane", PolygonStamped), ("borders", PolygonStamped),
                       ("obstacles", PointCloud2)):
        node.create_subscription(kind, f"row/{part}",
                                 lambda message, part=part: on_part(part, message),
                                 command_qos())
    return assembler


class RowFrameAssembler:
    """Exact-stamp join of the three row topics; keeps only the last few stamps."""

    def __init__(self, keep: int = 5) -> None:
        self._pending: dict[tuple[int, int], dict[str, object]] = {}
        self._keep = keep

    def add(self, part: str, message: PolygonStamped | PointCloud2) -> RowFrame | None:
        stamp = message.header.stamp
        key = (stamp.sec, stamp.nanosec)
        entry = self._pending.setdefault(key, {})
        entry[part] = message
        if len(self._pending) > self._keep:
            for old in sorted(self._pending)[: len(self._pending) - self._keep]:
                del self._pending[old]
        if not all(name in entry for name in _PARTS):
            return None
        del self._pending[key]
        return _decode(key, entry)


def _decode(stamp: tuple[int, int], entry: dict[str, object]) -> RowFrame:
    try:
        lane = polygon_to_lane(entry["lane"])
        borders = polygon_to_lane(entry["borders"])
        xyz = decode_cloud(entry["obstacles"]).xyz
        obstacles = np.asarray(xyz[:, :2], dtype=float)
    except ValueError as error:
        return RowFrame(stamp, None, None, np.zeros((0, 2)), str(error))
    extent = polygon_extent(entry["lane"])
    seen = extent[1] - extent[0] if extent is not None else None
    return RowFrame(stamp, lane, borders, obstacles, None, seen)
