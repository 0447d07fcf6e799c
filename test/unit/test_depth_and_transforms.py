"""Depth back-projection and camera extrinsics."""

import array
import math

import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, Image

from vineyard_nav.core.depth import DepthProjector, Intrinsics, depth_image_metres
from vineyard_nav.core.transforms import (
    camera_to_base_matrix,
    is_optical_frame,
    rotation_from_quaternion,
    rotation_from_rpy,
    rpy_from_rotation,
    transform_points,
)


def camera_info(width=8, height=6, f=4.0) -> CameraInfo:
    info = CameraInfo()
    info.width, info.height = width, height
    info.k = [f, 0.0, (width - 1) / 2, 0.0, f, (height - 1) / 2, 0.0, 0.0, 1.0]
    return info


def depth_message(depth: np.ndarray, encoding: str) -> Image:
    image = Image()
    image.height, image.width = depth.shape
    image.encoding = encoding
    image.step = depth.shape[1] * depth.dtype.itemsize
    image.data = array.array("B", depth.tobytes())
    return image


@pytest.mark.parametrize(("encoding", "depth"), [
    ("16UC1", np.full((6, 8), 2000, np.uint16)),
    ("32FC1", np.full((6, 8), 2.0, np.float32)),
])
def test_flat_wall_back_projects_to_its_distance(encoding, depth):
    depth[0, 0] = 0  # no data
    metres = depth_image_metres(depth_message(depth, encoding))
    projector = DepthProjector(Intrinsics.from_camera_info(camera_info()))
    points = projector.points(metres)
    assert points.shape == (47, 3)
    np.testing.assert_allclose(points[:, 2], 2.0)
    # The pixel right of the principal point lies at +x (optical frame: x right).
    assert points[:, 0].max() == pytest.approx(2.0 * 3.5 / 4.0)


def test_depth_errors_are_named():
    with pytest.raises(ValueError, match="unsupported depth encoding"):
        depth_image_metres(depth_message(np.zeros((2, 2), np.uint8), "mono8"))
    bad = depth_message(np.zeros((2, 2), np.uint16), "16UC1")
    bad.data = bad.data[:-1]
    with pytest.raises(ValueError, match="data length"):
        depth_image_metres(bad)
    info = camera_info()
    info.k = [0.0] * 9
    with pytest.raises(ValueError, match="intrinsics"):
        Intrinsics.from_camera_info(info)
    projector = DepthProjector(Intrinsics.from_camera_info(camera_info()))
    with pytest.raises(ValueError, match="CameraInfo says"):
        projector.points(np.zeros((3, 3), np.float32))


def test_optical_point_ahead_lands_ahead_of_the_rover():
    matrix = camera_to_base_matrix(0.3, 0.0, 0.5, 0.0, 0.0, 0.0, optical=True)
    ahead_right_down = transform_points(np.array([[0.5, 0.2, 2.0]]), matrix)[0]
    np.testing.assert_allclose(ahead_right_down, (2.3, -0.5, 0.3))


def test_pitched_down_camera_sees_ground_ahead():
    pitch = math.radians(20)  # positive pitch tips the x axis down in REP 103
    matrix = camera_to_base_matrix(0.0, 0.0, 1.0, 0.0, pitch, 0.0, optical=True)
    x, _, z = transform_points(np.array([[0.0, 0.0, 1.0 / math.sin(pitch)]]), matrix)[0]
    assert z == pytest.approx(0.0, abs=1e-9) and x > 0


def test_rpy_round_trip_and_quaternion():
    rotation = rotation_from_rpy(0.1, -0.2, 0.3)
    assert rpy_from_rotation(rotation) == pytest.approx((0.1, -0.2, 0.3))
    half = 0.15
    np.testing.assert_allclose(
        rotation_from_quaternion(0, 0, math.sin(half), math.cos(half)),
        rotation_from_rpy(0, 0, 0.3), atol=1e-12)
    with pytest.raises(ValueError):
        rotation_from_quaternion(0, 0, 0, 0)
    assert is_optical_frame("camera_0_depth_optical_frame") and not is_optical_frame("base_link")
