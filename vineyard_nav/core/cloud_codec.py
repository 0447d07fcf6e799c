"""sensor_msgs/PointCloud2 to numpy and back, without sensor_msgs_py (not on PyPI).

Decoding reads only the message's attributes (fields, point_step, row_step, width, height,
is_bigendian, data), so it works on rclpy messages, rosbags messages and test doubles alike.
The structured view shares the message buffer: no copy until points are selected.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

# sensor_msgs/PointField datatype constants.
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
DATATYPE_TO_DTYPE: dict[int, np.dtype] = {
    INT8: np.dtype("<i1"),
    UINT8: np.dtype("<u1"),
    INT16: np.dtype("<i2"),
    UINT16: np.dtype("<u2"),
    INT32: np.dtype("<i4"),
    UINT32: np.dtype("<u4"),
    FLOAT32: np.dtype("<f4"),
    FLOAT64: np.dtype("<f8"),
}
DTYPE_TO_DATATYPE = {dtype: datatype for datatype, dtype in DATATYPE_TO_DTYPE.items()}

# A cloud larger than this is refused before any buffer is touched (a D455 frame is 6.5 MB).
MAX_CLOUD_BYTES = 512 * 1024 * 1024


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """One PointField: where a named value sits inside each point."""

    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass(frozen=True, slots=True)
class DecodedCloud:
    """The finite points of a cloud; rgb is present when the cloud carries colour."""

    xyz: np.ndarray  # (N, 3) float32 or float64, finite rows only
    rgb: np.ndarray | None  # (N, 3) uint8, same rows as xyz
    total_points: int  # width * height, including the dropped NaN / Inf returns
    organised: bool
    # (N,) PCL-packed 0x00RRGGBB as uint32, same rows as xyz: colour without unpacking it.
    packed_rgb: np.ndarray | None = None


def _field_attributes(field: Any) -> FieldSpec:
    return FieldSpec(str(field.name), int(field.offset), int(field.datatype), int(field.count))


def structured_dtype(fields: Sequence[FieldSpec], point_step: int) -> np.dtype:
    """A numpy dtype that maps each field to its offset, padding included."""
    if point_step <= 0:
        raise ValueError(f"point_step must be positive, got {point_step}")
    names, formats, offsets = [], [], []
    for field in fields:
        if not field.name:
            raise ValueError("a PointField has an empty name")
        if field.name in names:
            raise ValueError(f"duplicated PointField '{field.name}'")
        if field.datatype not in DATATYPE_TO_DTYPE:
            raise ValueError(f"field '{field.name}' has unsupported datatype {field.datatype}")
        if field.count <= 0:
            raise ValueError(f"field '{field.name}' has zero size (count {field.count})")
        base = DATATYPE_TO_DTYPE[field.datatype]
        size = base.itemsize * field.count
        if field.offset < 0 or field.offset + size > point_step:
            raise ValueError(
                f"field '{field.name}' (offset {field.offset}, {size} bytes) does not fit in "
                f"point_step {point_step}"
            )
        names.append(field.name)
        formats.append(base if field.count == 1 else (base, (field.count,)))
        offsets.append(field.offset)
    return np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step}
    )


def structured_view(message: Any) -> np.ndarray:
    """Zero-copy (height, width) structured view of a PointCloud2's data.

    Raises ValueError naming the problem for every layout a driver should never send.
    """
    if bool(message.is_bigendian):
        raise ValueError("big-endian point clouds are not supported")
    width, height = int(message.width), int(message.height)
    point_step, row_step = int(message.point_step), int(message.row_step)
    if width < 0 or height < 0:
        raise ValueError(f"negative cloud size {width}x{height}")
    fields = [_field_attributes(field) for field in message.fields]
    dtype = structured_dtype(fields, point_step)
    if row_step < width * point_step:
        raise ValueError(
            f"row_step {row_step} is smaller than width {width} x point_step {point_step}"
        )
    expected = row_step * height
    if expected > MAX_CLOUD_BYTES:
        raise ValueError(f"cloud of {expected} bytes exceeds the {MAX_CLOUD_BYTES} byte limit")
    buffer = memoryview(message.data).cast("B") if len(message.data) else b""
    if len(buffer) != expected:
        raise ValueError(
            f"data length {len(buffer)} does not match height {height} x row_step {row_step}"
            f" = {expected} (width {width}, point_step {point_step})"
        )
    if width * height == 0:
        return np.zeros((height, width), dtype=dtype)
    return np.ndarray(
        shape=(height, width), dtype=dtype, buffer=buffer, strides=(row_step, point_step)
    )


def _require_xyz(view: np.ndarray) -> None:
    names = view.dtype.names or ()
    missing = [axis for axis in ("x", "y", "z") if axis not in names]
    if missing:
        raise ValueError(f"point cloud has no {'/'.join(missing)} field (fields: {names})")
    for axis in ("x", "y", "z"):
        if view.dtype.fields[axis][0].shape:
            raise ValueError(f"field '{axis}' must have count 1")


def unpack_rgb(packed: np.ndarray) -> np.ndarray:
    """PCL packs colour as 0x00RRGGBB in the bits of a float32 (or a uint32)."""
    bits = np.ascontiguousarray(packed).view(np.uint32)
    return np.stack(((bits >> 16) & 0xFF, (bits >> 8) & 0xFF, bits & 0xFF), axis=1).astype(
        np.uint8
    )


def pack_rgb(rgb: np.ndarray) -> np.ndarray:
    """Inverse of unpack_rgb: (N, 3) uint8 to float32 with the PCL bit layout."""
    rgb = np.asarray(rgb, dtype=np.uint32)
    bits = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
    return bits.astype(np.uint32).view(np.float32)


def _packed_float32_xyz(view: np.ndarray) -> np.ndarray | None:
    """One strided copy for the common layout (x, y, z float32 at 0/4/8, no row padding)."""
    fields = view.dtype.fields
    layout = tuple((fields[a][0], fields[a][1]) for a in "xyz")
    step = view.dtype.itemsize
    if layout != tuple((np.dtype("<f4"), offset) for offset in (0, 4, 8)) or step % 4:
        return None
    if view.size and view.ndim == 2 and view.strides != (view.shape[1] * step, step):
        return None
    base = view.reshape(-1).view(np.uint8).reshape(-1) if view.size else np.zeros(0, np.uint8)
    return np.ascontiguousarray(base.view("<f4").reshape(-1, step // 4)[:, :3])


def decode_cloud(message: Any, with_colour: bool = False,
                 packed_colour: bool = False, stride: int = 1) -> DecodedCloud:
    """The finite x, y, z (and optionally colour) of any PointCloud2 layout.

    packed_colour keeps the colour as packed uint32 (one strided copy, no unpacking) for
    consumers that decode the colour of a few points only. stride reads every stride-th
    pixel of each row and column of an organised cloud, every stride-th point of an
    unorganised one (core.pixel_stride), before any copy. total_points counts the points
    read.
    """
    if stride < 1:
        raise ValueError(f"stride must be at least 1, got {stride}")
    view = structured_view(message)
    _require_xyz(view)
    if stride > 1 and view.ndim == 2:
        view = view[::stride, ::stride] if view.shape[0] > 1 else view[:, ::stride]
    xyz = _packed_float32_xyz(view)
    if xyz is None:
        dtype = np.result_type(*(view.dtype[a] for a in "xyz"))
        if not np.issubdtype(dtype, np.floating):
            dtype = np.dtype(np.float32)
        # Field by field from the (possibly strided) view: the padding is never copied.
        xyz = np.empty((*view.shape, 3), dtype=dtype)
        for column, axis in enumerate("xyz"):
            xyz[..., column] = view[axis]
        xyz = xyz.reshape(-1, 3)
    # One test over the flat array; the per-row mask only when a point is not finite
    # (np.all along a 3-wide axis alone cost 1.7 ms of a 2 ms decode at 424x240).
    if not xyz.flags.writeable:  # x, y, z alone in a read-only buffer: the view itself
        xyz = xyz.copy()
    finite_values = np.isfinite(xyz)
    all_finite = bool(finite_values.all())
    if not all_finite:
        finite = finite_values[:, 0] & finite_values[:, 1] & finite_values[:, 2]
        xyz = xyz[finite]
    rgb = packed_rgb = None
    names = view.dtype.names or ()
    if with_colour or packed_colour:
        colour_field = "rgb" if "rgb" in names else "rgba" if "rgba" in names else None
        if colour_field is not None and view.dtype[colour_field].itemsize == 4:
            packed = view[colour_field].reshape(-1)
            packed = packed if all_finite else packed[finite]
            if with_colour:
                rgb = unpack_rgb(packed)
            if packed_colour:
                packed_rgb = np.ascontiguousarray(packed).view(np.uint32)
    return DecodedCloud(xyz, rgb, int(view.size), organised=int(message.height) > 1,
                        packed_rgb=packed_rgb)


def pack_points(
    columns: Mapping[str, np.ndarray],
) -> tuple[list[FieldSpec], int, np.ndarray]:
    """Interleave named columns into point records for a PointCloud2.

    Returns the fields, the point_step and the packed records as a contiguous uint8 array.
    Columns are 1-D arrays of equal length; their dtype picks the PointField datatype.
    """
    lengths = {len(values) for values in columns.values()}
    if len(lengths) > 1:
        raise ValueError(f"columns have different lengths: {sorted(lengths)}")
    count = lengths.pop() if lengths else 0
    fields, formats, offset = [], [], 0
    for name, values in columns.items():
        dtype = np.asarray(values).dtype.newbyteorder("<")
        if dtype not in DTYPE_TO_DATATYPE:
            raise ValueError(f"column '{name}' has unsupported dtype {dtype}")
        fields.append(FieldSpec(name, offset, DTYPE_TO_DATATYPE[dtype]))
        formats.append((name, dtype))
        offset += dtype.itemsize
    records = np.empty(count, dtype=np.dtype(formats))
    for name, values in columns.items():
        records[name] = values
    return fields, offset, records.view(np.uint8).reshape(-1)
