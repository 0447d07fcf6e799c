"""Target detector on synthetic coloured clouds and colour + depth images of a vineyard row."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from target_scenes import (
    CANOPY,
    CRATE_RED,
    CRATE_SIZE,
    SOIL,
    box_surface,
    crate_at,
    scene,
    shaded,
    vineyard_background,
    with_depth_noise,
)
from vineyard_nav.core.depth import Intrinsics
from vineyard_nav.core.targets import (
    TargetDetection,
    TargetDetector,
    TargetDetectorConfig,
    hue_lookup_table,
)
from vineyard_nav.core.transforms import CameraMount


@pytest.fixture
def detector() -> TargetDetector:
    return TargetDetector()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(7)


# ---------------------------------------------------------------------------- point cloud
@pytest.mark.parametrize(("x", "y"), [(3.0, -0.75), (2.0, 0.8), (4.0, -0.6), (1.2, -0.7)])
def test_crate_among_vines_is_found_at_its_centre(detector, rng, x, y):
    points, colours = scene(rng, [crate_at(x, y)])
    detections = detector.detect_in_cloud(points, colours)
    assert len(detections) == 1
    detection = detections[0]
    error = np.linalg.norm(np.subtract(detection.position, (x, y, 0.15)))
    assert error < 0.05, detection
    assert 0.2 < detection.confidence <= 1.0
    # Depth noise along the viewing direction inflates dx a little with range.
    assert np.allclose(detection.size, CRATE_SIZE, atol=0.12)
    assert detection.point_count >= TargetDetectorConfig().minimum_points


def test_far_crate_is_found_with_a_bias_toward_the_rover(detector, rng):
    """At 5.5 m the top face is seen at 1.5 degrees and depth noise is 6 cm RMS: the far edge
    is barely observed, so the centre comes out short along x (the approach refines it)."""
    points, colours = scene(rng, [crate_at(5.5, -0.6)])
    detections = detector.detect_in_cloud(points, colours)
    assert len(detections) == 1
    error = np.subtract(detections[0].position, (5.5, -0.6, 0.15))
    assert -0.25 < error[0] < 0.05 and abs(error[1]) < 0.03 and abs(error[2]) < 0.03


def grazing_view_crate(x: float, y: float, rng, rows=(0.05, 0.3)):
    """A crate as a camera 0.45 m up sees it from afar: a dense front face and a few sparse
    pixel rows across the top, 0.2 m or more apart (what the ray-cast simulator produces)."""
    count = 400
    front = np.column_stack((np.full(count, x - 0.25), rng.uniform(y - 0.175, y + 0.175, count),
                             rng.uniform(0.0, 0.3, count)))
    top = [np.column_stack((np.full(12, x - 0.25 + offset), rng.uniform(y - 0.17, y + 0.17, 12),
                            np.full(12, 0.3))) for offset in rows]
    points = with_depth_noise(np.concatenate([front, *top]), rng)
    return points.astype(np.float32), shaded(CRATE_RED, len(points), rng)


def add(background, crate):
    return (np.concatenate((background[0], crate[0])), np.concatenate((background[1], crate[1])))


def test_crate_seen_only_from_the_front_is_completed_behind_its_face(detector, rng):
    points, colours = add(vineyard_background(rng), grazing_view_crate(4.5, -0.6, rng, rows=()))
    detections = detector.detect_in_cloud(points, colours)
    assert len(detections) == 1
    assert np.linalg.norm(np.subtract(detections[0].position, (4.5, -0.6, 0.15))) < 0.06
    assert detections[0].size[0] == pytest.approx(0.5, abs=0.05)


def test_fragments_of_one_crate_give_one_detection(detector, rng):
    crate = grazing_view_crate(4.0, 0.6, rng)
    points, colours = add(vineyard_background(rng), crate)
    detections = detector.detect_in_cloud(points, colours)
    assert len(detections) == 1
    assert np.linalg.norm(np.subtract(detections[0].position, (4.0, 0.6, 0.15))) < 0.06


def test_vines_ground_and_grass_alone_give_no_detection(detector):
    for seed in range(5):
        points, colours = scene(np.random.default_rng(seed))
        assert detector.detect_in_cloud(points, colours) == []


def test_two_crates_give_two_detections(detector, rng):
    points, colours = scene(rng, [crate_at(2.5, -0.75), crate_at(3.4, -0.75)])
    detections = detector.detect_in_cloud(points, colours)
    assert len(detections) == 2
    found = sorted(detection.position[0] for detection in detections)
    assert found == pytest.approx([2.5, 3.4], abs=0.05)


@pytest.mark.parametrize(("name", "size"), [
    ("post", (0.1, 0.1, 1.5)),
    ("wall", (2.5, 0.1, 1.2)),
    ("sticker", (0.08, 0.01, 0.08)),
])
def test_size_gating_rejects_red_things_that_are_not_crates(detector, rng, name, size):
    points, colours = scene(rng, [((3.0, -0.8, 0.5 * size[2]), size, CRATE_RED)])
    assert detector.detect_in_cloud(points, colours) == [], name


def test_red_thing_hanging_on_the_wire_is_rejected(detector, rng):
    points, colours = scene(rng, [((3.0, -0.9, 1.1), CRATE_SIZE, CRATE_RED)])
    assert detector.detect_in_cloud(points, colours) == []


def test_orange_crate_is_a_target_and_a_yellow_one_is_not(detector, rng):
    orange = scene(rng, [crate_at(3.0, 0.75, colour=(235, 120, 20))])
    assert len(detector.detect_in_cloud(*orange)) == 1
    yellow = scene(rng, [crate_at(3.0, 0.75, colour=(230, 200, 30))])
    assert detector.detect_in_cloud(*yellow) == []


def test_red_hue_wraps_around_zero():
    table = hue_lookup_table(((340.0, 40.0),))
    degrees = np.arange(256) * 360.0 / 256.0
    assert table[degrees >= 345].all() and table[degrees <= 35].all()
    assert not table[(degrees > 45) & (degrees < 335)].any()
    detector = TargetDetector()
    # Magenta-red (hue about 350) and orange-red (hue about 10) both match.
    mask = detector.colour_mask(np.array([[220, 30, 60], [220, 60, 30], [60, 160, 40]], np.uint8))
    assert mask.tolist() == [True, True, False]


def test_hue_range_without_wrap_selects_only_its_band(rng):
    blue = TargetDetector(TargetDetectorConfig(hue_ranges=((200.0, 250.0),)))
    points, colours = scene(rng, [crate_at(3.0, -0.75, colour=(30, 70, 200))])
    assert len(blue.detect_in_cloud(points, colours)) == 1
    assert TargetDetector().detect_in_cloud(points, colours) == []


def test_crate_at_an_angle_keeps_its_size_match(detector, rng):
    straight = detector.detect_in_cloud(*scene(rng, [crate_at(3.0, -0.75)]))[0]
    angle = np.radians(25.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0],
                         [0, 0, 1]])
    centre = np.array([3.0, -0.75, 0.15])
    box_points, box_colours = box_surface(centre, CRATE_SIZE, CRATE_RED, rng)
    turned = (box_points - centre) @ rotation.T + centre
    background, background_colours = vineyard_background(rng)
    detections = detector.detect_in_cloud(np.concatenate((background, turned)),
                                          np.concatenate((background_colours, box_colours)))
    assert len(detections) == 1
    assert detections[0].confidence >= 0.8 * straight.confidence


def test_nan_points_and_empty_clouds_are_harmless(detector, rng):
    points, colours = scene(rng, [crate_at(3.0, -0.75)])
    points[::7] = np.nan
    detections = detector.detect_in_cloud(points, colours)
    assert len(detections) == 1 and detections[0].is_finite()
    assert detector.detect_in_cloud(np.zeros((0, 3)), np.zeros((0, 3), np.uint8)) == []


def test_mismatched_inputs_are_refused(detector):
    with pytest.raises(ValueError, match="rgb"):
        detector.detect_in_cloud(np.zeros((5, 3)), np.zeros((4, 3), np.uint8))
    with pytest.raises(ValueError, match="xyz"):
        detector.detect_in_cloud(np.zeros((5, 2)), np.zeros((5, 2), np.uint8))


def test_confidence_drops_for_a_sparse_partial_crate(detector, rng):
    full = detector.detect_in_cloud(*scene(rng, [crate_at(3.0, -0.75)]))[0]
    points, colours = scene(rng, [crate_at(3.0, -0.75)])
    red = detector.colour_mask(colours)
    keep = ~red | (np.random.default_rng(1).random(len(red)) < 0.15)
    keep &= ~red | (points[:, 0] < 3.0)  # the far half is hidden
    partial = detector.detect_in_cloud(points[keep], colours[keep])
    assert len(partial) == 1
    assert partial[0].confidence < full.confidence


def test_red_mixed_with_leaves_scores_below_a_solid_crate(detector, rng):
    """Colour purity: a crate-sized patch where half the points are green is not a crate."""
    solid = detector.detect_in_cloud(*scene(rng, [crate_at(3.0, -0.75)]))[0]
    points, colours = scene(rng, [crate_at(3.0, -0.75)])
    red = np.flatnonzero(detector.colour_mask(colours))
    leaves = red[np.random.default_rng(2).random(len(red)) < 0.5]
    colours[leaves] = shaded(CANOPY, len(leaves), rng)
    mixed = detector.detect_in_cloud(points, colours)
    assert len(mixed) == 1
    assert mixed[0].confidence < 0.85 * solid.confidence


@pytest.mark.parametrize(("field", "value"), [
    ("minimum_saturation", 1.5),
    ("voxel_size", 0.0),
    ("hue_ranges", ()),
    ("hue_ranges", ((10.0, 400.0),)),
    ("maximum_footprint", 0.1),
    ("morphology_kernel", 4),
    ("expected_size", (0.5, 0.0, 0.3)),
    ("full_confidence_points", 5),
    ("maximum_range", float("nan")),
])
def test_config_validation_names_the_bad_field(field, value):
    config = dataclasses.replace(TargetDetectorConfig(), **{field: value})
    with pytest.raises(ValueError, match=field):
        config.validate()


def test_default_config_is_valid():
    TargetDetectorConfig().validate()


# ------------------------------------------------------------------------ colour + depth image
def render(boxes, intrinsics: Intrinsics, camera_to_base: np.ndarray, rng):
    """Ray-cast boxes over a soil ground plane and green vine walls into RGB + depth images."""
    rows, columns = np.mgrid[0:intrinsics.height, 0:intrinsics.width]
    rays_optical = np.stack(((columns - intrinsics.cx) / intrinsics.fx,
                             (rows - intrinsics.cy) / intrinsics.fy,
                             np.ones(rows.shape)), axis=-1).reshape(-1, 3)
    rays = rays_optical @ camera_to_base[:3, :3].T
    origin = camera_to_base[:3, 3]
    distance = np.full(len(rays), np.inf)
    colour = np.zeros((len(rays), 3), np.uint8)

    def paint(hit_distance, base, spread=0.08):
        closer = hit_distance < distance
        distance[closer] = hit_distance[closer]
        colour[closer] = shaded(base, int(closer.sum()), rng, spread)

    with np.errstate(divide="ignore", invalid="ignore"):
        ground = np.where(rays[:, 2] < 0, -origin[2] / rays[:, 2], np.inf)
        paint(ground, SOIL)
        for wall_y in (-1.1, 1.1):
            wall = (wall_y - origin[1]) / rays[:, 1]
            height = origin[2] + wall * rays[:, 2]
            paint(np.where((wall > 0) & (height < 1.8), wall, np.inf), CANOPY, 0.15)
        for centre, size, base in boxes:
            low = np.asarray(centre) - 0.5 * np.asarray(size)
            high = np.asarray(centre) + 0.5 * np.asarray(size)
            first = (low - origin) / rays
            second = (high - origin) / rays
            enter = np.nanmax(np.minimum(first, second), axis=1)
            leave = np.nanmin(np.maximum(first, second), axis=1)
            paint(np.where((leave >= enter) & (enter > 0), enter, np.inf), base)
    z_optical = distance.copy()  # rays have unit optical z, so the ray parameter is depth
    z_optical[~np.isfinite(z_optical) | (z_optical > 6.0)] = 0.0
    shape = (intrinsics.height, intrinsics.width)
    return colour.reshape(*shape, 3), z_optical.reshape(shape).astype(np.float32)


D455 = Intrinsics(fx=212.0, fy=212.0, cx=211.5, cy=119.5, width=424, height=240)


def test_image_path_finds_the_crate_it_sees():
    rng = np.random.default_rng(3)
    mount = CameraMount(x=0.25, y=0.0, z=0.45)
    camera_to_base = mount.matrix(optical=True)
    rgb, depth = render([crate_at(3.0, -0.75)], D455, camera_to_base, rng)
    detections = TargetDetector().detect_in_image(rgb, depth, D455, camera_to_base)
    assert len(detections) == 1
    assert np.linalg.norm(np.subtract(detections[0].position, (3.0, -0.75, 0.15))) < 0.05
    bgr = TargetDetector().detect_in_image(rgb[:, :, ::-1].copy(), depth, D455, camera_to_base,
                                           encoding="bgr8")
    assert bgr == detections


def test_image_path_with_no_crate_and_with_a_red_wall():
    rng = np.random.default_rng(4)
    camera_to_base = CameraMount().matrix(optical=True)
    rgb, depth = render([], D455, camera_to_base, rng)
    assert TargetDetector().detect_in_image(rgb, depth, D455, camera_to_base) == []
    wall = ((3.0, -1.0, 0.6), (2.5, 0.1, 1.2), CRATE_RED)
    rgb, depth = render([wall], D455, camera_to_base, rng)
    assert TargetDetector().detect_in_image(rgb, depth, D455, camera_to_base) == []


def test_image_path_with_a_pitched_camera_and_two_crates():
    rng = np.random.default_rng(5)
    camera_to_base = CameraMount(x=0.2, z=0.6, pitch=np.radians(10.0)).matrix(optical=True)
    crates = [crate_at(2.5, 0.75), crate_at(3.5, -0.75)]
    rgb, depth = render(crates, D455, camera_to_base, rng)
    detections = TargetDetector().detect_in_image(rgb, depth, D455, camera_to_base)
    found = sorted(tuple(np.round(d.position[:2], 2)) for d in detections)
    assert len(found) == 2
    assert np.allclose(found, [(2.5, 0.75), (3.5, -0.75)], atol=0.05)


def test_image_path_refuses_bad_inputs():
    detector = TargetDetector()
    rgb = np.zeros((240, 424, 3), np.uint8)
    with pytest.raises(ValueError, match="sizes differ"):
        detector.detect_in_image(rgb, np.zeros((10, 10)), D455, np.eye(4))
    with pytest.raises(ValueError, match="encoding"):
        detector.detect_in_image(rgb, np.zeros((240, 424)), D455, np.eye(4), encoding="yuv")
    with pytest.raises(ValueError, match="4x4"):
        detector.detect_in_image(rgb, np.zeros((240, 424)), D455, np.eye(3))


def test_detection_is_a_plain_value():
    detection = TargetDetection((1.0, 2.0, 0.1), (0.5, 0.3, 0.3), 0.9, 100)
    assert detection.is_finite()
    assert not TargetDetection((np.nan, 0.0, 0.0), (0.5, 0.3, 0.3), 0.9, 100).is_finite()


def test_points_in_the_optical_frame_give_the_same_detections(detector, rng):
    """The node hands over sensor-frame points and the mount; only candidates are moved."""
    xyz, rgb = scene(rng, boxes=[crate_at(2.5, -0.7), crate_at(4.0, 0.8)])
    base_to_optical = np.linalg.inv(CameraMount().matrix(optical=True))
    optical = xyz @ base_to_optical[:3, :3].T + base_to_optical[:3, 3]
    expected = detector.detect_in_cloud(xyz, rgb)
    found = detector.detect_in_cloud(optical, rgb, CameraMount().matrix(optical=True))
    assert len(expected) == 2 and len(found) == 2
    for ours, theirs in zip(found, expected, strict=True):
        np.testing.assert_allclose(ours.position, theirs.position, atol=1e-9)
        assert ours.confidence == pytest.approx(theirs.confidence, abs=1e-9)
    background, colours = scene(rng)
    optical = background @ base_to_optical[:3, :3].T + base_to_optical[:3, 3]
    assert detector.detect_in_cloud(optical, colours, CameraMount().matrix(optical=True)) == []
