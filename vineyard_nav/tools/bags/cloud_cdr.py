"""A recorded sensor_msgs/PointCloud2's CDR bytes to its points, without rosbags' detours.

rosbags' generic deserialiser copies the whole message (it slices off the 4-byte CDR header)
and walks it field by field, which for a 7 MB 848x480 RealSense cloud costs milliseconds a
frame. The standard message has a fixed layout, so parse_pointcloud2 reads it with a few
struct calls and hands the data back as a zero-copy numpy view into the raw buffer. It is
deliberately narrow: little-endian CDR of the standard definition only. For anything else
(big-endian, a bag whose PointCloud2 definition differs, truncated or trailing bytes, bad
strings) it returns None and the caller uses rosbags, so malformed messages still fail with
rosbags' own reasons. The result has the attributes decode_cloud and replay read.

cloud_xyz then takes the points out for the common layout (x, y, z float32 at 0/4/8, as
RealSense, Velodyne and most drivers send them) with one 12-byte block copy per point and an
all-finite test over the whole array: exactly decode_cloud's xyz, several times faster than
decode_cloud, which copies three float columns and tests the rows one by one
(`vineyard-nav bench replay`, column read, measures the whole read).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from vineyard_nav.core.cloud_codec import structured_view

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
# The types the fixed layout below stands for; a bag's own definitions must match them.
LAYOUT_TYPES = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/PointField",
                "std_msgs/msg/Header", "builtin_interfaces/msg/Time")
LITTLE_ENDIAN_CDR = b"\x00\x01"
HEADER_BYTES = 4  # encapsulation; CDR alignment counts from the byte after it
_UINT32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")
_TWO_UINT32 = struct.Struct("<II")
_FLOAT32 = np.dtype("<f4")
_XYZ_LAYOUT = ((_FLOAT32, 0), (_FLOAT32, 4), (_FLOAT32, 8))
_FIELD_TAIL = struct.Struct("<IB")  # offset, datatype; count follows after 3 padding bytes
POINT_FIELD_MIN_BYTES = 13  # empty name (4 + 1) + offset, datatype, padding, count (9)


@dataclass(frozen=True, slots=True)
class Time:
    sec: int
    nanosec: int


@dataclass(frozen=True, slots=True)
class Header:
    stamp: Time
    frame_id: str


@dataclass(frozen=True, slots=True)
class PointField:
    name: str
    offset: int
    datatype: int
    count: int


@dataclass(frozen=True, slots=True)
class PointCloud2:
    """The message's values; data is a read-only uint8 view of the raw bytes."""

    header: Header
    height: int
    width: int
    fields: tuple[PointField, ...]
    is_bigendian: bool
    point_step: int
    row_step: int
    data: np.ndarray
    is_dense: bool


def standard_layout(typestore: Any, reference: Any) -> bool:
    """True when the typestore (a bag's own definitions) defines the message as reference."""
    try:
        return all(typestore.fielddefs[name][1] == reference.fielddefs[name][1]
                   for name in LAYOUT_TYPES)
    except (KeyError, AttributeError, IndexError, TypeError):
        return False


class _MalformedError(Exception):
    """Anything the fast path does not accept; the caller falls back to rosbags."""


class _Cursor:
    """Reads little-endian CDR with alignment counted from the end of the 4-byte header."""

    __slots__ = ("pos", "raw", "size")

    def __init__(self, raw: bytes | memoryview) -> None:
        self.raw, self.pos, self.size = raw, HEADER_BYTES, len(raw)

    def align(self, boundary: int) -> None:
        body = self.pos - HEADER_BYTES
        self.pos = HEADER_BYTES + ((body + boundary - 1) & -boundary)

    def take(self, layout: struct.Struct, boundary: int = 4) -> tuple[int, ...]:
        self.align(boundary)
        end = self.pos + layout.size
        if end > self.size:
            raise _MalformedError
        values = layout.unpack_from(self.raw, self.pos)
        self.pos = end
        return values

    def uint32(self) -> int:
        return self.take(_UINT32)[0]

    def byte(self) -> int:
        if self.pos >= self.size:
            raise _MalformedError
        value = self.raw[self.pos]
        self.pos += 1
        return value

    def string(self) -> str:
        length = self.uint32()  # includes the terminating NUL
        end = self.pos + length
        if length < 1 or end > self.size or self.raw[end - 1] != 0:
            raise _MalformedError
        try:
            text = bytes(self.raw[self.pos:end - 1]).decode()
        except UnicodeDecodeError as error:
            raise _MalformedError from error
        self.pos = end
        return text


def parse_pointcloud2(raw: bytes | memoryview) -> PointCloud2 | None:
    """The cloud in raw (a whole CDR message), or None when rosbags should read it instead."""
    if len(raw) < HEADER_BYTES or bytes(raw[:2]) != LITTLE_ENDIAN_CDR:
        return None
    try:
        return _parse(_Cursor(raw))
    except _MalformedError:
        return None


def _parse(cursor: _Cursor) -> PointCloud2:
    sec, nanosec = cursor.take(_TIME)
    frame_id = cursor.string()
    height, width = cursor.take(_TWO_UINT32)
    count = cursor.uint32()
    if cursor.pos + count * POINT_FIELD_MIN_BYTES > cursor.size:
        raise _MalformedError
    fields = []
    for _ in range(count):
        name = cursor.string()
        offset, datatype = cursor.take(_FIELD_TAIL)
        fields.append(PointField(name, offset, datatype, cursor.uint32()))
    is_bigendian = bool(cursor.byte())
    point_step, row_step = cursor.take(_TWO_UINT32)
    length = cursor.uint32()
    start = cursor.pos
    cursor.pos += length
    is_dense = bool(cursor.byte())
    # rosbags' own check: at most the 3 bytes of CDR end padding may follow the message.
    if cursor.size > cursor.pos + 3:
        raise _MalformedError
    data = np.frombuffer(cursor.raw, dtype=np.uint8, count=length, offset=start)
    return PointCloud2(Header(Time(sec, nanosec), frame_id), height, width, tuple(fields),
                       is_bigendian, point_step, row_step, data, is_dense)


def cloud_xyz(message: Any) -> np.ndarray | None:
    """decode_cloud(message).xyz for x, y, z float32 at 0/4/8, else None (use decode_cloud).

    Always a contiguous, aligned copy, as decode_cloud gives: MCAP packs its records, so the
    data of a recorded cloud is rarely 4-byte aligned, and an unaligned view would send the
    row fitter's transform down another numpy code path (other rounding). A malformed cloud
    raises decode_cloud's own ValueError (the same structured view checks it); a layout this
    does not cover returns None before any copy.
    """
    view = structured_view(message)
    fields = view.dtype.fields or {}
    if any(axis not in fields for axis in "xyz"):
        return None
    if tuple((fields[axis][0], fields[axis][1]) for axis in "xyz") != _XYZ_LAYOUT:
        return None
    if view.size == 0:
        return np.zeros((0, 3), dtype=np.float32)
    blocks = np.dtype({"names": ["xyz"], "formats": ["V12"], "offsets": [0],
                       "itemsize": view.dtype.itemsize})
    xyz = np.ascontiguousarray(view.view(blocks)["xyz"]).view(_FLOAT32).reshape(-1, 3)
    finite = np.isfinite(xyz)
    if finite.all():
        return xyz
    return xyz[finite[:, 0] & finite[:, 1] & finite[:, 2]]
