"""PointCloud2 decoding and encoding, on real sensor_msgs messages."""

import array

import numpy as np
import pytest
from sensor_msgs.msg import PointCloud2, PointField

from vineyard_nav.core.cloud_codec import FLOAT32, UINT16, decode_cloud, structured_view
from vineyard_nav.ros.messages import columns_to_cloud, make_header, points_to_cloud


def realsense_cloud(xyz: np.ndarray, rgb: np.ndarray) -> PointCloud2:
    """The realsense2_camera layout: x, y, z, (4 bytes padding), rgb at 16, point_step 20."""
    records = np.zeros(len(xyz), dtype=np.dtype(
        {"names": ["x", "y", "z", "rgb"], "formats": ["<f4"] * 4, "offsets": [0, 4, 8, 16],
         "itemsize": 20}))
    records["x"], records["y"], records["z"] = xyz.T
    bits = (rgb[:, 0].astype(np.uint32) << 16) | (rgb[:, 1].astype(np.uint32) << 8) | rgb[:, 2]
    records["rgb"] = bits.view(np.float32)
    message = PointCloud2()
    message.height, message.width = 1, len(xyz)
    message.fields = [PointField(name=n, offset=o, datatype=FLOAT32, count=1)
                      for n, o in (("x", 0), ("y", 4), ("z", 8), ("rgb", 16))]
    message.point_step, message.row_step = 20, 20 * len(xyz)
    message.data = array.array("B", records.tobytes())
    return message


def velodyne_cloud(rings: int, columns: int) -> tuple[PointCloud2, np.ndarray]:
    """The VLP-16 layout: x y z intensity float32, ring uint16, time float32, step 22."""
    dtype = np.dtype({"names": ["x", "y", "z", "intensity", "ring", "time"],
                      "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
                      "offsets": [0, 4, 8, 12, 16, 18], "itemsize": 22})
    records = np.zeros((rings, columns), dtype=dtype)
    rng = np.random.default_rng(1)
    xyz = rng.uniform(-5, 5, size=(rings, columns, 3)).astype(np.float32)
    xyz[0, :3] = np.nan  # no return
    records["x"], records["y"], records["z"] = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    records["ring"] = np.arange(rings)[:, None]
    message = PointCloud2()
    message.height, message.width = rings, columns
    message.fields = [PointField(name=n, offset=o, datatype=d, count=1) for n, o, d in (
        ("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 12, FLOAT32),
        ("ring", 16, UINT16), ("time", 18, FLOAT32))]
    message.point_step, message.row_step = 22, 22 * columns
    message.data = array.array("B", records.tobytes())
    return message, xyz


def test_realsense_layout_round_trip_with_colour_and_nan_dropped():
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(50, 3)).astype(np.float32)
    xyz[7] = (np.nan, 0, 1)
    xyz[9] = (np.inf, 0, 1)
    xyz[20] = (0, -np.inf, 1)
    xyz[33] = (0, 1, np.nan)
    rgb = rng.integers(0, 256, size=(50, 3), dtype=np.uint8)
    decoded = decode_cloud(realsense_cloud(xyz, rgb), with_colour=True)
    keep = np.isfinite(xyz).all(axis=1)
    assert decoded.total_points == 50 and not decoded.organised and len(decoded.xyz) == 46
    np.testing.assert_array_equal(decoded.xyz, xyz[keep])
    np.testing.assert_array_equal(decoded.rgb, rgb[keep])


def test_velodyne_layout_organised_with_no_return():
    message, xyz = velodyne_cloud(16, 30)
    decoded = decode_cloud(message)
    assert decoded.organised and decoded.total_points == 480
    assert decoded.xyz.shape == (477, 3)
    np.testing.assert_array_equal(decoded.xyz, xyz.reshape(-1, 3)[3:])
    assert structured_view(message)["ring"][5, 0] == 5


def test_structured_view_is_zero_copy():
    message = points_to_cloud(np.ones((10, 3), np.float32), make_header("base_link"))
    view = structured_view(message)
    message.data[0:4] = array.array("B", np.float32(7.0).tobytes())
    assert view["x"][0, 0] == 7.0


def test_row_padding_is_respected():
    xyz = np.arange(12, dtype=np.float32).reshape(4, 3)
    records = np.zeros((2, 2 * 12 + 8), dtype=np.uint8)  # 8 bytes of padding per row
    records[:, :24] = xyz.reshape(2, 6).view(np.uint8).reshape(2, 24)
    message = PointCloud2()
    message.height, message.width, message.point_step, message.row_step = 2, 2, 12, 32
    message.fields = [PointField(name=n, offset=4 * i, datatype=FLOAT32, count=1)
                      for i, n in enumerate("xyz")]
    message.data = array.array("B", records.tobytes())
    np.testing.assert_array_equal(decode_cloud(message).xyz, xyz)


def test_empty_cloud_is_valid():
    message = points_to_cloud(np.zeros((0, 3), np.float32), make_header("base_link"))
    decoded = decode_cloud(message)
    assert decoded.xyz.shape == (0, 3) and decoded.total_points == 0


def test_encode_columns_round_trip():
    columns = {"x": np.arange(5, dtype=np.float32), "y": np.ones(5, np.float32),
               "z": np.zeros(5, np.float32), "ring": np.arange(5, dtype=np.uint16)}
    message = columns_to_cloud(columns, make_header("velodyne"))
    assert message.point_step == 14 and message.width == 5
    view = structured_view(message)
    np.testing.assert_array_equal(view["ring"].ravel(), np.arange(5))


@pytest.mark.parametrize(("mutate", "reason"), [
    (lambda m: setattr(m, "fields", m.fields[1:]), "no x field"),
    (lambda m: setattr(m, "data", m.data[:-1]), "data length"),
    (lambda m: setattr(m, "is_bigendian", True), "big-endian"),
    (lambda m: m.fields.__setitem__(0, PointField(name="x", offset=0, datatype=42, count=1)),
     "unsupported datatype"),
    (lambda m: m.fields.__setitem__(0, PointField(name="x", offset=0, datatype=7, count=0)),
     "zero size"),
    (lambda m: m.fields.__setitem__(1, PointField(name="x", offset=4, datatype=7, count=1)),
     "duplicated"),
    (lambda m: setattr(m, "row_step", 3), "row_step"),
    (lambda m: setattr(m, "point_step", 0), "point_step"),
    (lambda m: m.fields.__setitem__(2, PointField(name="z", offset=18, datatype=7, count=1)),
     "does not fit"),
])
def test_bad_layouts_raise_a_clear_value_error(mutate, reason):
    message = realsense_cloud(np.zeros((4, 3), np.float32), np.zeros((4, 3), np.uint8))
    mutate(message)
    with pytest.raises(ValueError, match=reason):
        decode_cloud(message)
