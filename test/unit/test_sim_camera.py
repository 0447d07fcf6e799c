"""Simulated D455 and VLP-16: geometry, noise, ranges, frames, and the realistic frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vineyard_nav.core.depth import DepthProjector, Intrinsics
from vineyard_nav.core.transforms import CameraMount, camera_to_base_matrix, transform_points
from vineyard_nav.sim.camera import DepthCamera, DepthCameraModel, material_fractions
from vineyard_nav.sim.frames import realistic_row_frame
from vineyard_nav.sim.lidar import Lidar, LidarModel
from vineyard_nav.sim.meshes import Material, MeshBuilder, box_template, instance, rotation_z
from vineyard_nav.sim.rover import HUSKY, Rover
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.scene import TaggedScene
from vineyard_nav.sim.simulation import mount_from_settings
from vineyard_nav.sim.world import VineyardWorld

SMALL = DepthCameraModel(width=160, height=90, dropout_fraction=0.0)
LEVEL_AT_ORIGIN = np.eye(4)
# A camera 1 m up at the world origin, looking along world +x.
MOUNT = CameraMount(x=0.0, y=0.0, z=1.0)


def box_scene(*boxes: tuple[tuple[float, float, float], tuple[float, float, float], Material]):
    """A scene of axis-aligned boxes given as (centre, size, material)."""
    builder = MeshBuilder()
    for centre, size, material in boxes:
        vertices, triangles = instance(box_template(), np.array([size]), rotation_z(np.zeros(1)),
                                       np.array([centre]))
        builder.add(vertices, triangles, material, (200, 40, 30), 0)
    return TaggedScene({"boxes": builder})


def wall_at(distance: float) -> TaggedScene:
    """A wall facing the camera, wider and taller than its field of view at that distance."""
    return box_scene(((distance + 0.5, 0.0, 1.0), (1.0, 40.0, 40.0), Material.OBSTACLE))


@pytest.fixture(scope="module")
def straight() -> VineyardWorld:
    return VineyardWorld.build(Scenario())


def test_flat_wall_depth_is_the_wall_distance_with_d455_noise():
    camera = DepthCamera(wall_at(3.0), SMALL, MOUNT)
    frame = camera.capture(LEVEL_AT_ORIGIN, np.random.default_rng(1))
    z = frame.points[:, 2]
    assert len(z) == SMALL.width * SMALL.height
    assert np.mean(z) == pytest.approx(3.0, abs=0.003)
    assert np.std(z) == pytest.approx(0.002 * 3.0**2, rel=0.15)


def test_noise_grows_with_the_square_of_range():
    spreads = []
    for distance in (1.5, 4.5):
        frame = DepthCamera(wall_at(distance), SMALL, MOUNT).capture(
            LEVEL_AT_ORIGIN, np.random.default_rng(2))
        spreads.append(np.std(frame.points[:, 2]))
    assert spreads[1] / spreads[0] == pytest.approx(9.0, rel=0.25)


def test_points_fill_exactly_the_field_of_view():
    frame = DepthCamera(wall_at(2.0), SMALL, MOUNT).capture(LEVEL_AT_ORIGIN,
                                                          np.random.default_rng(3))
    x_angle = np.degrees(np.arctan(np.abs(frame.points[:, 0]) / frame.points[:, 2]))
    y_angle = np.degrees(np.arctan(np.abs(frame.points[:, 1]) / frame.points[:, 2]))
    assert 43.0 < x_angle.max() < 43.5
    assert 28.5 < y_angle.max() < 29.0


@pytest.mark.parametrize(("distance", "expect_points"), [(0.3, False), (0.6, True),
                                                          (5.5, True), (6.6, False)])
def test_returns_outside_the_depth_range_are_dropped(distance, expect_points):
    frame = DepthCamera(wall_at(distance), SMALL, MOUNT).capture(LEVEL_AT_ORIGIN,
                                                               np.random.default_rng(4))
    assert (len(frame.points) > 0.9 * SMALL.width * SMALL.height) == expect_points
    if expect_points:
        assert frame.points[:, 2].min() >= 0.4 and frame.points[:, 2].max() <= 6.0
    else:
        assert len(frame.points) == 0


def test_dropout_fraction_removes_that_share_of_pixels():
    model = DepthCameraModel(width=160, height=90, dropout_fraction=0.25)
    frame = DepthCamera(wall_at(2.0), model, MOUNT).capture(LEVEL_AT_ORIGIN,
                                                          np.random.default_rng(5))
    assert len(frame.points) / (160 * 90) == pytest.approx(0.75, abs=0.015)


def test_optical_frame_is_z_forward_x_right_y_down():
    # Boxes ahead, to the left of and above the camera's line of sight (world: x fwd, y left).
    ahead = box_scene(((3.0, 0.0, 1.0), (0.2, 0.2, 0.2), Material.OBSTACLE))
    left = box_scene(((3.0, 1.0, 1.0), (0.2, 0.2, 0.2), Material.OBSTACLE))
    above = box_scene(((3.0, 0.0, 1.8), (0.2, 0.2, 0.2), Material.OBSTACLE))
    means = []
    for scene in (ahead, left, above):
        frame = DepthCamera(scene, SMALL, MOUNT).capture(LEVEL_AT_ORIGIN, np.random.default_rng(6))
        assert len(frame.points) > 0
        means.append(frame.points.mean(axis=0))
    (ax, ay, az), (lx, _, lz), (_, uy, _) = means
    assert az == pytest.approx(2.9, abs=0.05) and abs(ax) < 0.02 and abs(ay) < 0.02
    assert lx < -0.8 and lz > 2.8
    assert uy < -0.6


def test_pitched_down_mount_sees_the_ground_nearer():
    ground = box_scene(((5.0, 0.0, -0.5), (20.0, 20.0, 1.0), Material.GROUND))
    nearest = []
    for pitch in (0.0, math.radians(15.0)):
        mount = CameraMount(z=0.5, pitch=pitch)
        frame = DepthCamera(ground, SMALL, mount).capture(LEVEL_AT_ORIGIN,
                                                        np.random.default_rng(7))
        base = transform_points(frame.points, frame.camera_to_base)
        assert np.all(np.abs(base[:, 2]) < 0.05)
        nearest.append(base[:, 0].min() - mount.x)
    assert nearest[0] == pytest.approx(0.5 / math.tan(math.radians(29.0)), abs=0.03)
    assert nearest[1] == pytest.approx(0.5 / math.tan(math.radians(44.0)), abs=0.03)


def test_depth_image_and_intrinsics_reproduce_the_cloud():
    scene = box_scene(((3.0, 0.3, 1.0), (0.5, 0.5, 0.5), Material.OBSTACLE),
                      ((4.5, -0.5, 1.2), (0.5, 1.0, 1.0), Material.OBSTACLE))
    frame = DepthCamera(scene, SMALL, MOUNT).capture(LEVEL_AT_ORIGIN, np.random.default_rng(8),
                                                   with_images=True)
    assert frame.depth_image.dtype == np.uint16 and frame.depth_image.shape == (90, 160)
    assert np.count_nonzero(frame.depth_image) == len(frame.points)
    assert frame.colour_image.shape == (90, 160, 3)
    k = frame.intrinsics
    intrinsics = Intrinsics(k[0, 0], k[1, 1], k[0, 2], k[1, 2], 160, 90)
    projected = DepthProjector(intrinsics, 0.1, 10.0).points(frame.depth_image * 1e-3)
    order = np.argsort(frame.pixel_index)
    np.testing.assert_allclose(projected, frame.points[order], atol=1e-5)
    hit_pixels = frame.colour_image.reshape(-1, 3)[frame.pixel_index]
    np.testing.assert_array_equal(hit_pixels, frame.rgb)


def test_colour_follows_the_hit_material():
    scene = box_scene(((3.0, 0.0, 1.0), (0.5, 0.5, 0.5), Material.TARGET))
    frame = DepthCamera(scene, SMALL, MOUNT).capture(LEVEL_AT_ORIGIN, np.random.default_rng(9))
    red, green, blue = frame.rgb.astype(float).mean(axis=0)
    assert red > 2.5 * green and red > 2.5 * blue
    assert set(frame.material) == {Material.TARGET}


def test_same_seed_same_frame(straight):
    camera = DepthCamera(straight, SMALL, MOUNT)
    first = camera.capture(LEVEL_AT_ORIGIN, np.random.default_rng(10))
    again = camera.capture(LEVEL_AT_ORIGIN, np.random.default_rng(10))
    other = camera.capture(LEVEL_AT_ORIGIN, np.random.default_rng(11))
    np.testing.assert_array_equal(first.points, again.points)
    np.testing.assert_array_equal(first.rgb, again.rgb)
    assert not np.array_equal(first.points[:100], other.points[:100])


def test_plant_points_land_on_the_row_lines_through_the_mount(straight):
    rover = Rover.in_world(straight)
    camera = DepthCamera(straight, DepthCameraModel(), rover.spec.camera_mount)
    frame = camera.capture(rover.base_to_world(), np.random.default_rng(12))
    world_points = transform_points(frame.points, frame.camera_to_world)
    base_points = transform_points(frame.points, frame.camera_to_base)
    np.testing.assert_allclose(frame.camera_to_world, rover.base_to_world() @ frame.camera_to_base)
    plant = np.isin(frame.material, [Material.TRUNK, Material.CANOPY])
    ground = frame.material == Material.GROUND
    rows = np.array([straight.row_lines[k].point_at(0.0)[1] for k in straight.row_lines])
    nearest_row = np.min(np.abs(world_points[plant, 1, None] - rows[None]), axis=1)
    assert np.quantile(nearest_row, 0.95) < 0.35
    assert np.all(np.abs(base_points[ground, 2]) < 0.03)
    assert np.all(base_points[:, 0] > 0.0)


def test_realistic_frame_is_mostly_ground_and_vines(straight):
    points, rgb, camera_to_base = realistic_row_frame(424, 240, seed=0)
    assert points.dtype == np.float32 and rgb.dtype == np.uint8
    assert points.shape == rgb.shape and points.shape[1] == 3
    assert 40_000 < len(points) < 100_000
    assert np.all(points[:, 2] > 0.39) and np.all(points[:, 2] < 6.01)
    base = transform_points(points, camera_to_base)
    assert np.mean((base[:, 2] > -0.1) & (base[:, 2] < 2.0)) > 0.99
    rover = Rover.in_world(straight)
    frame = DepthCamera(straight, DepthCameraModel(), rover.spec.camera_mount).capture(
        rover.base_to_world(), np.random.default_rng(0))
    shares = material_fractions(frame)
    assert shares["ground"] + shares["canopy"] + shares["trunk"] > 0.95
    assert shares["ground"] > 0.3 and shares["canopy"] > 0.2
    again, _, _ = realistic_row_frame(424, 240, seed=0)
    np.testing.assert_array_equal(points, again)


def test_lidar_is_organised_with_nan_for_no_return(straight):
    lidar = Lidar(straight, LidarModel(), CameraMount(x=0.0, z=0.5))
    base = camera_to_base_matrix(5.0, 0.0, 0.0, 0.0, 0.0, 0.0, optical=False)
    scan = lidar.scan(base, np.random.default_rng(13))
    assert scan.x.shape == (16, 1800) and scan.ring.dtype == np.uint16
    assert set(np.unique(scan.ring)) == set(range(16))
    assert np.all(np.diff(scan.time[0]) > 0) and scan.time.max() < 0.1
    # The top beam clears the 1.8 m canopy along the lane and sees sky; the bottom one always
    # finds ground.
    assert np.isnan(scan.x[15]).mean() > 0.03
    assert np.isfinite(scan.x[0]).mean() > 0.99
    valid = np.isfinite(scan.x)
    assert np.array_equal(valid, np.isfinite(scan.intensity))
    elevation = np.degrees(np.arctan2(scan.z, np.hypot(scan.x, scan.y)))
    expected = np.linspace(-15.0, 15.0, 16)[:, None]
    assert np.nanmax(np.abs(elevation - expected)) < 0.5
    # The lowest beam hits flat ground at h / tan(15 deg) where nothing stands in between.
    behind = scan.x[0, 850:950]
    assert np.nanmedian(-behind) == pytest.approx(0.5 / math.tan(math.radians(15.0)), abs=0.05)
    assert len(scan.valid_points()) == int(valid.sum())


def test_scenario_mount_override_keeps_the_preset_fields_it_does_not_set():
    scenario = Scenario.from_dict({"rover": "husky", "camera": {"mount": {"pitch_deg": 10.0}}})
    mount = mount_from_settings(scenario.camera.mount, HUSKY.camera_mount)
    assert mount.pitch == pytest.approx(math.radians(10.0))
    assert (mount.x, mount.z) == (HUSKY.camera_mount.x, HUSKY.camera_mount.z)
    assert mount_from_settings(None, HUSKY.camera_mount) is HUSKY.camera_mount
