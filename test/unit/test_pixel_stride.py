"""The pixel stride a consumer reads a large frame at, and the strided cloud decode."""

import array

import numpy as np
from sensor_msgs.msg import PointCloud2, PointField

from vineyard_nav.core.cloud_codec import FLOAT32, decode_cloud
from vineyard_nav.core.collision_guard_config import CollisionGuardConfig
from vineyard_nav.core.pixel_stride import (
    FITTER_PIXELS,
    pixel_stride,
    point_stride,
    strided_pixels,
)


def test_the_fitter_reads_848x480_as_the_424x240_it_is_tuned_on():
    assert pixel_stride(848, 480, FITTER_PIXELS) == 2
    assert strided_pixels(848, 480, 2) == 424 * 240
    assert pixel_stride(424, 240, FITTER_PIXELS) == 1
    assert pixel_stride(640, 480, FITTER_PIXELS) == 1  # under twice the budget: all of it


def test_the_guard_keeps_at_least_its_point_budget():
    budget = CollisionGuardConfig().max_points
    for width, height in ((424, 240), (640, 480), (848, 480), (1280, 720)):
        stride = pixel_stride(width, height, budget)
        assert strided_pixels(width, height, stride) >= min(budget, width * height)
        assert strided_pixels(width, height, stride + 1) < budget or width * height < budget
    assert pixel_stride(848, 480, budget) == 3


def test_a_configured_stride_wins():
    assert pixel_stride(848, 480, FITTER_PIXELS, configured=1) == 1
    assert pixel_stride(424, 240, FITTER_PIXELS, configured=4) == 4


def _organised_cloud(height: int, width: int, step: int = 20) -> tuple[PointCloud2, np.ndarray]:
    """x, y, z float32 at 0/4/8 and rgb at 16 (the RealSense layout), ordered."""
    rng = np.random.default_rng(3)
    xyz = rng.uniform(-3, 3, size=(height, width, 3)).astype(np.float32)
    xyz[min(1, height - 1), 2] = np.nan
    raw = np.zeros((height, width, step // 4), np.float32)
    raw[..., :3] = xyz
    raw[..., 4] = (np.arange(height * width, dtype=np.uint32).reshape(height, width)
                   ).view(np.float32)
    message = PointCloud2()
    message.height, message.width = height, width
    message.fields = [PointField(name=n, offset=o, datatype=FLOAT32, count=1)
                      for n, o in (("x", 0), ("y", 4), ("z", 8), ("rgb", 16))]
    message.point_step, message.row_step = step, step * width
    message.data = array.array("B", raw.tobytes())
    return message, xyz


def test_a_strided_decode_reads_every_nth_pixel_of_each_row_and_column():
    message, xyz = _organised_cloud(6, 8)
    cloud = decode_cloud(message, packed_colour=True, stride=2)
    expected = xyz[::2, ::2].reshape(-1, 3)
    finite = np.isfinite(expected).all(axis=1)
    assert cloud.total_points == 12
    np.testing.assert_array_equal(cloud.xyz, expected[finite])
    indices = np.arange(48, dtype=np.uint32).reshape(6, 8)[::2, ::2].reshape(-1)
    np.testing.assert_array_equal(cloud.packed_rgb, indices[finite])


def test_an_unorganised_cloud_is_read_at_every_nth_point():
    message, xyz = _organised_cloud(1, 30)
    cloud = decode_cloud(message, stride=3)
    expected = xyz.reshape(-1, 3)[::3]
    assert cloud.total_points == 10
    np.testing.assert_array_equal(cloud.xyz, expected[np.isfinite(expected).all(axis=1)])


def test_the_stride_over_an_unorganised_cloud_keeps_the_budget():
    budget = CollisionGuardConfig().max_points
    assert point_stride(349_000, budget) == 8  # a D455 848x480 default (unordered) cloud
    assert 349_000 // point_stride(349_000, budget) >= budget
    assert point_stride(349_000, FITTER_PIXELS) == 3
    assert point_stride(29_000, FITTER_PIXELS) == 1  # a VLP-16 sweep: all of it
    assert point_stride(349_000, FITTER_PIXELS, configured=2) == 4
