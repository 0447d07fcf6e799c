"""Faults that deliver frames: invalid depth, a near occluder, a partly covered lens; and the
organised (ordered_pc) camera cloud."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vineyard_nav.core.cloud_codec import decode_cloud
from vineyard_nav.core.transforms import CameraMount
from vineyard_nav.ros.messages import make_header, realsense_cloud
from vineyard_nav.sim.camera import DepthCamera, DepthCameraModel, organised_cloud
from vineyard_nav.sim.faults import (
    LENS_DIRT_COLOUR,
    NEAR_OBJECT_COLOUR,
    NO_FAULTS,
    SensorFaults,
    camera_occlusion,
    covered_rows,
)
from vineyard_nav.sim.lidar import Lidar
from vineyard_nav.sim.rover import Rover
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.world import VineyardWorld

MODEL = DepthCameraModel(width=160, height=90)


@pytest.fixture(scope="module")
def world() -> VineyardWorld:
    return VineyardWorld.build(Scenario())


@pytest.fixture(scope="module")
def base(world) -> np.ndarray:
    return Rover.in_world(world).base_to_world()


def capture(world, base, faults=NO_FAULTS, model=MODEL, seed=1):
    camera = DepthCamera(world, model, CameraMount(x=0.2, z=0.45))
    return camera.capture(base, np.random.default_rng(seed), with_images=True, faults=faults)


def test_invalid_depth_keeps_the_colour_stream_but_no_depth(world, base):
    clean = capture(world, base)
    broken = capture(world, base, SensorFaults(invalid_depth=True))
    assert len(clean.points) > 0.5 * MODEL.width * MODEL.height
    assert len(broken.points) == 0 and len(broken.rgb) == 0
    assert broken.depth_image.shape == (90, 160) and not broken.depth_image.any()
    np.testing.assert_array_equal(broken.colour_image, clean.colour_image)


def test_a_near_object_fills_the_view_inside_the_minimum_range(world, base):
    frame = capture(world, base, SensorFaults(near_occlusion=True))
    assert len(frame.points) == 0 and not frame.depth_image.any()
    assert np.all(frame.colour_image == NEAR_OBJECT_COLOUR)
    # A sensor with a shorter minimum range sees what is there: a surface 0.3 m away.
    close_range = dataclasses.replace(MODEL, min_range=0.1, dropout_fraction=0.0)
    seen = capture(world, base, SensorFaults(near_occlusion=True), close_range)
    assert len(seen.points) == MODEL.width * MODEL.height
    np.testing.assert_allclose(seen.points[:, 2], 0.3, atol=0.002)
    assert np.all(seen.material == 0)
    assert np.all(seen.rgb == NEAR_OBJECT_COLOUR)


@pytest.mark.parametrize("fraction", [0.25, 0.6, 1.0])
def test_a_partly_covered_lens_loses_the_bottom_share_of_the_image(world, base, fraction):
    clean = capture(world, base)
    frame = capture(world, base, SensorFaults(occluded_fraction=fraction))
    covered = covered_rows(MODEL.height, fraction)
    assert covered == {0.25: 23, 0.6: 54, 1.0: 90}[fraction]
    rows = frame.pixel_index // MODEL.width
    assert len(rows) == 0 or rows.max() < MODEL.height - covered
    assert not frame.depth_image[MODEL.height - covered:].any()
    assert np.all(frame.colour_image[MODEL.height - covered:] == LENS_DIRT_COLOUR)
    clear = MODEL.height - covered
    clean_rows = clean.pixel_index // MODEL.width
    if clear:
        expected = np.count_nonzero(clean_rows < clear)
        assert np.count_nonzero(rows < clear) == pytest.approx(expected, rel=0.05)
        # The same scene above the dirt, up to the sensor's colour noise.
        difference = frame.colour_image[:clear].astype(int) - clean.colour_image[:clear]
        assert np.mean(np.abs(difference)) < 8.0
    else:
        assert len(frame.points) == 0


def test_occlusion_masks_are_cached_and_validated():
    faults = SensorFaults(occluded_fraction=0.5)
    assert camera_occlusion(160, 90, faults) is camera_occlusion(160, 90, faults)
    assert camera_occlusion(160, 90, SensorFaults(invalid_depth=True)) is None
    assert not SensorFaults().active and SensorFaults(occluded_fraction=0.1).active
    with pytest.raises(ValueError, match="occluded_fraction"):
        SensorFaults(occluded_fraction=1.5)


def test_lidar_faults_act_on_the_beams_they_cover(world, base):
    lidar = Lidar(world, mount=CameraMount(x=0.0, z=0.5))
    clean = lidar.scan(base, np.random.default_rng(2))
    assert np.isfinite(clean.x).mean() > 0.6
    invalid = lidar.scan(base, np.random.default_rng(2), SensorFaults(invalid_depth=True))
    assert not np.isfinite(invalid.x).any() and not np.isfinite(invalid.intensity).any()
    dirty = lidar.scan(base, np.random.default_rng(2), SensorFaults(occluded_fraction=0.25))
    assert not np.isfinite(dirty.x[:4]).any()
    assert np.isfinite(dirty.x[4:]).mean() == pytest.approx(np.isfinite(clean.x[4:]).mean(),
                                                            abs=0.01)
    near = lidar.scan(base, np.random.default_rng(2), SensorFaults(near_occlusion=True))
    azimuth = np.degrees(np.arctan2(clean.y, clean.x))
    ahead, behind = np.abs(azimuth) < 30.0, np.abs(azimuth) > 40.0
    assert not np.isfinite(near.x[ahead]).any()
    assert np.isfinite(near.x[behind]).mean() == pytest.approx(
        np.isfinite(clean.x[behind]).mean(), abs=0.01)


def test_the_organised_cloud_has_one_point_per_pixel_and_nan_for_no_data(world, base):
    frame = capture(world, base, SensorFaults(occluded_fraction=0.5))
    points, rgb = organised_cloud(frame, MODEL)
    assert points.shape == (MODEL.width * MODEL.height, 3) and rgb.shape == points.shape
    finite = np.isfinite(points[:, 0])
    assert np.array_equal(np.flatnonzero(finite), np.sort(frame.pixel_index))
    np.testing.assert_array_equal(points[frame.pixel_index], frame.points)
    assert np.isnan(points[45 * 160:]).all()
    message = realsense_cloud(points, rgb, make_header("camera_depth_optical_frame"),
                              height=MODEL.height)
    assert (message.height, message.width, message.point_step) == (90, 160, 20)
    assert message.row_step == 160 * 20 and not message.is_dense
    decoded = decode_cloud(message, with_colour=True)
    np.testing.assert_array_equal(decoded.xyz, points[finite])
    with pytest.raises(ValueError, match="do not fill"):
        realsense_cloud(points[:-1], rgb[:-1], make_header("x"), height=MODEL.height)
