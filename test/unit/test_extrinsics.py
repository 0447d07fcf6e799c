"""A tf2 TransformStamped becomes the same 4x4 matrix the camera_* parameters give."""

import math

import numpy as np
import pytest
from tf_messages import OPTICAL_QUATERNION, quaternion_from_rpy, quaternion_product, transform

from vineyard_nav.core.transforms import camera_to_base_matrix
from vineyard_nav.ros.extrinsics import body_matrix, transform_to_matrix

MOUNTS = [(0.25, 0.0, 0.45, 0.0, 0.0, 0.0), (0.31, -0.032, 0.52, 0.02, 0.17, -0.05),
          (-0.1, 0.2, 1.5, -0.3, 0.6, 2.5)]


@pytest.mark.parametrize("mount", MOUNTS)
def test_a_body_frame_transform_matches_the_mount_parameters(mount):
    x, y, z, roll, pitch, yaw = mount
    message = transform("base_link", "camera_0_link", (x, y, z),
                        quaternion_from_rpy(roll, pitch, yaw))
    np.testing.assert_allclose(transform_to_matrix(message),
                               camera_to_base_matrix(*mount, optical=False), atol=1e-12)


@pytest.mark.parametrize("mount", MOUNTS)
def test_an_optical_frame_transform_matches_the_optical_rotation(mount):
    x, y, z, roll, pitch, yaw = mount
    quaternion = quaternion_product(quaternion_from_rpy(roll, pitch, yaw), OPTICAL_QUATERNION)
    message = transform("base_link", "camera_0_depth_optical_frame", (x, y, z), quaternion)
    matrix = transform_to_matrix(message)
    np.testing.assert_allclose(matrix, camera_to_base_matrix(*mount, optical=True), atol=1e-12)
    # The sensor model's body axes come back from the optical frame's pose.
    np.testing.assert_allclose(body_matrix(matrix, "camera_0_depth_optical_frame"),
                               camera_to_base_matrix(*mount, optical=False), atol=1e-12)
    assert body_matrix(matrix, "velodyne") is matrix


def test_an_unnormalised_quaternion_is_normalised():
    quaternion = tuple(3.0 * v for v in quaternion_from_rpy(0.1, 0.2, 0.3))
    message = transform("base_link", "camera_0_link", (0.2, 0.0, 0.4), quaternion)
    np.testing.assert_allclose(transform_to_matrix(message),
                               camera_to_base_matrix(0.2, 0.0, 0.4, 0.1, 0.2, 0.3, False),
                               atol=1e-12)


@pytest.mark.parametrize("translation, quaternion", [
    ((0.2, math.nan, 0.4), (0.0, 0.0, 0.0, 1.0)),
    ((0.2, 0.0, math.inf), (0.0, 0.0, 0.0, 1.0)),
    ((0.2, 0.0, 0.4), (0.0, 0.0, 0.0, 0.0)),
    ((0.2, 0.0, 0.4), (0.0, math.nan, 0.0, 1.0)),
])
def test_a_broken_transform_is_refused(translation, quaternion):
    with pytest.raises(ValueError):
        transform_to_matrix(transform("base_link", "camera_0_link", translation, quaternion))
