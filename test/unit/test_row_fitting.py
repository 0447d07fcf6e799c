"""Row fitting on synthetic D455 frames with known borders (see synthetic_rows.py).

Tolerances: border offset 0.05 m and angle 2 degrees against the truth, as the issue asks;
the 2D grid quantises borders to 0.05 m cells, so about half of that is used up by design.
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from synthetic_rows import Box, Vineyard, sky_only, true_borders, vineyard_cloud
from vineyard_nav.core.geometry import LaneMode, Line, RowStatus, middle_line
from vineyard_nav.core.obstacle_memory import ObstacleMemory, ObstacleMemoryConfig
from vineyard_nav.core.row_fitting import (
    RowFitResult,
    RowFitter,
    RowFitterConfig,
    baseline_fit,
    baseline_fit_camera,
)
from vineyard_nav.core.transforms import CameraMount
from vineyard_nav.core.voxel_filter import (
    VoxelLattice,
    estimate_ground,
    neighbour_counts,
    statistical_keep,
    voxelise,
)

OFFSET_TOLERANCE = 0.05
ANGLE_TOLERANCE = math.radians(2.0)
MOUNT = CameraMount()
# The simulator's Husky: camera on the front rail at 0.6 m, pitched down 6 degrees.
HUSKY_MOUNT = CameraMount(x=0.35, z=0.6, pitch=math.radians(6.0))


@lru_cache(maxsize=64)
def cloud(scene: Vineyard, frame: str = "base", seed: int = 1) -> np.ndarray:
    points = vineyard_cloud(scene, seed=seed, frame=frame, mount=MOUNT)
    points.flags.writeable = False
    return points


def fit(scene: Vineyard, config: RowFitterConfig | None = None) -> RowFitResult:
    return RowFitter(config).fit(cloud(scene))


def assert_line_near(line: Line | None, truth: Line, what: str = "border") -> None:
    assert line is not None, f"{what} missing"
    offset = abs(line.intercept - truth.intercept) * math.cos(truth.angle)
    assert offset <= OFFSET_TOLERANCE, f"{what} offset off by {offset:.3f} m: {line} vs {truth}"
    angle = abs(line.angle - truth.angle)
    assert angle <= ANGLE_TOLERANCE, f"{what} angle off by {math.degrees(angle):.2f} deg"


def assert_borders(result: RowFitResult, scene: Vineyard) -> None:
    assert result.status is RowStatus.OK, result.status
    left, right = true_borders(scene)
    assert_line_near(result.left_border, left, "left border")
    assert_line_near(result.right_border, right, "right border")


# Geometry of the row -------------------------------------------------------------------------
@pytest.mark.parametrize("scene", [
    Vineyard(),
    Vineyard(row_angle_deg=10.0),
    Vineyard(row_angle_deg=-10.0),
    Vineyard(rover_offset=0.4),
    Vineyard(rover_offset=-0.45, row_angle_deg=6.0),
    Vineyard(half_width=1.26),
], ids=["straight", "angled_left", "angled_right", "offset_left", "offset_right_angled",
        "wide_row"])
def test_borders_match_the_known_rows(scene):
    assert_borders(fit(scene), scene)


# 2.5 m and 4 m between plant lines (canopy 0.4 m thick): the paper's real straight vineyard
# and its pergola, both driven by a Husky; the defaults were set on 1.5 m rows.
WIDE_ROWS = [
    Vineyard(half_width=1.05, depth_noise=True),
    Vineyard(half_width=1.05, row_angle_deg=10.0, rover_offset=0.6, depth_noise=True),
    Vineyard(half_width=1.05, row_angle_deg=-10.0, rover_offset=-0.6, depth_noise=True),
    Vineyard(half_width=1.8, depth_noise=True),
    Vineyard(half_width=1.8, row_angle_deg=-10.0, rover_offset=0.6, depth_noise=True),
    Vineyard(half_width=1.8, row_angle_deg=10.0, rover_offset=-0.6, depth_noise=True),
    Vineyard(half_width=1.8, rover_offset=1.5, depth_noise=True),
    Vineyard(half_width=1.8, pergola=True, canopy_bottom=0.8, canopy_top=2.3,
             canopy_density=0.9, post_spacing=5.0, depth_noise=True),
    Vineyard(half_width=1.8, pergola=True, canopy_bottom=0.8, canopy_top=2.3,
             canopy_density=0.9, post_spacing=5.0, row_angle_deg=8.0, rover_offset=0.8),
]
WIDE_IDS = ["2p5", "2p5_angled_offset_left", "2p5_angled_offset_right", "4m",
            "4m_angled_offset_left", "4m_angled_offset_right", "4m_offset_1p5", "4m_pergola",
            "4m_pergola_angled_offset"]


@pytest.mark.parametrize("mount", [MOUNT, HUSKY_MOUNT], ids=["jackal", "husky"])
@pytest.mark.parametrize("scene", WIDE_ROWS, ids=WIDE_IDS)
def test_wide_rows_fit_within_5_cm_and_2_degrees(scene, mount):
    assert scene.row_spacing in (pytest.approx(2.5), pytest.approx(4.0))
    points = vineyard_cloud(scene, seed=4, frame="camera", mount=mount)
    fitter = RowFitter(RowFitterConfig(safety_margin=0.4))
    result = fitter.fit_camera(points, mount.matrix())
    assert_borders(result, scene)
    assert len(result.obstacle_points) == 0
    # The lane is the whole row less the margins, and the width is remembered as measured.
    width = 2.0 * scene.half_width
    assert fitter.last_row_width == pytest.approx(width, abs=0.1)
    lane_width = result.lane.left.y_at(2.0) - result.lane.right.y_at(2.0)
    assert lane_width == pytest.approx((width - 0.8) / math.cos(math.radians(
        scene.row_angle_deg)), abs=0.1)


def test_wide_row_with_one_side_missing_keeps_its_measured_width():
    two_sided = Vineyard(half_width=1.8)
    one_sided = dataclasses.replace(two_sided, right_row=False, next_rows=False)
    fitter = RowFitter()
    assert fitter.fit(cloud(two_sided)).status is RowStatus.OK
    result = fitter.fit(cloud(one_sided))
    assert result.status is RowStatus.ONE_SIDE_MISSING and result.synthesised_side == "right"
    assert_line_near(result.right_border, true_borders(one_sided)[1], "remembered right border")


def test_border_cells_lie_on_their_lines_and_inside_the_grid():
    result = fit(Vineyard())
    grid = result.grid
    assert grid is not None
    assert grid.occupied.shape == grid.free.shape == (120, 140)
    assert grid.origin == (0.0, -3.5) and grid.resolution == 0.05
    for cells, line in ((result.left_border_cells, result.left_border),
                        (result.right_border_cells, result.right_border)):
        assert len(cells) >= 60
        assert np.max(np.abs(cells[:, 1] - line.y_at(cells[:, 0]))) <= 0.1
    free_y = grid.y_centres[np.nonzero(grid.free[grid.x_centres > 2.0])[1]]
    assert free_y.min() > result.right_border.intercept - 0.05
    assert free_y.max() < result.left_border.intercept + 0.05


def test_gaps_with_the_next_row_visible_do_not_pull_the_lines():
    scene = Vineyard(missing_left=(3,), missing_right=(2, 3))
    result = fit(scene)
    assert_borders(result, scene)
    # The gaps were really seen: the free space reaches the next row through them.
    grid = result.grid
    reach = grid.y_centres[np.nonzero(grid.free)[1]]
    assert reach.max() > true_borders(scene)[0].intercept + 1.0
    assert reach.min() < true_borders(scene)[1].intercept - 1.0


@pytest.mark.parametrize("missing, status", [
    (tuple(range(3, 9)), RowStatus.OK),  # the near row's first plants still in view
    (tuple(range(0, 9)), RowStatus.ONE_SIDE_MISSING),  # nothing of the near row in view
], ids=["near_plants_left", "all_gap"])
def test_a_long_gap_does_not_make_the_next_row_a_border(missing, status):
    """Through a gap of several plants most slices of that side see the next row out; with
    a width remembered, the border stays on the near row (or is synthesised from it)."""
    gap = Vineyard(missing_left=missing)
    truth = true_borders(gap)[0]
    fitter = RowFitter()
    assert fitter.fit(cloud(Vineyard())).status is RowStatus.OK
    result = fitter.fit(cloud(gap))
    assert result.status is status
    assert_line_near(result.left_border, truth, "left border")
    assert fitter.last_row_width == pytest.approx(2.0 * gap.half_width, abs=0.1)
    # Without a width to hold it to, the next row outnumbers the near plants.
    fresh = RowFitter().fit(cloud(gap))
    assert fresh.left_border.intercept > truth.intercept + 1.5


def test_a_wider_row_with_both_borders_within_a_width_is_taken_as_it_is():
    """A border less than the remembered width from the rover is no next row: the width
    was remembered wrong (a narrower block before), and the new one is measured."""
    fitter = RowFitter()
    assert fitter.fit(cloud(Vineyard(half_width=0.5))).status is RowStatus.OK
    wider = Vineyard()  # 1.82 m against the 1.0 m remembered
    assert_borders(fitter.fit(cloud(wider)), wider)
    assert fitter.last_row_width == pytest.approx(2.0 * wider.half_width, abs=0.1)


@pytest.mark.parametrize("passing", [
    Vineyard(half_width=0.25),  # narrower than the rover's 2 safety_margin
    Vineyard(half_width=0.7, rows_start=2.0, rows_end=3.2),  # borders on 1.15 m of row
], ids=["too_narrow", "short_borders"])
def test_a_passing_view_does_not_replace_the_remembered_width(passing):
    """A headland turn's views can fit two borders close together or on a plant or two; a
    width remembered from them would squeeze the next lane (see the test above)."""
    fitter = RowFitter()
    assert fitter.fit(cloud(Vineyard())).status is RowStatus.OK
    remembered = fitter.last_row_width
    assert fitter.fit(cloud(passing)).status is RowStatus.OK
    assert fitter.last_row_width == remembered


def test_grass_below_z_min_is_not_a_border_or_an_obstacle():
    scene = Vineyard(grass_height=0.12)
    result = fit(scene)
    assert_borders(result, scene)
    assert len(result.obstacle_points) == 0


def test_pergola_canopy_above_z_max_is_cropped():
    scene = Vineyard(pergola=True, half_width=1.96, canopy_bottom=0.8, canopy_top=2.3,
                     canopy_density=0.9, post_spacing=5.0)
    result = fit(scene)
    assert_borders(result, scene)
    assert len(result.obstacle_points) == 0
    # Keeping the roof (z_max above it) closes the row: the crop is what makes this work.
    roofed = fit(scene, RowFitterConfig(z_max=2.6))
    assert roofed.status is not RowStatus.OK or len(roofed.obstacle_points) > 100


def test_noisy_depth_still_fits():
    scene = Vineyard(depth_noise=True)
    assert_borders(fit(scene), scene)


def test_sparse_canopy_and_posts_still_fit():
    scene = Vineyard(canopy_density=0.3, leaf_roughness=0.1, post_spacing=5.0)
    result = fit(scene)
    assert_borders(result, scene)


def test_bare_rows_of_posts_and_trunks_fit():
    """Winter: no leaves, only trunks every 1.1 m and posts every 2 m on the plant line.

    Such a view is mostly ground, below f_points = 0.2; both borders still fit, so it is a
    row, not an empty view, with the default configuration as with a lowered f_points.
    """
    scene = Vineyard(canopy_density=0.0, canopy_thickness=0.1, trunk_width=0.1,
                     post_spacing=2.0, next_rows=False)
    result = fit(scene)
    assert result.view_fraction < RowFitterConfig().min_point_fraction
    assert result.status is RowStatus.OK
    assert_borders(result, scene)
    assert_borders(fit(scene, RowFitterConfig(min_point_fraction=0.02)), scene)
    assert len(result.left_border_cells) < 40  # it really is sparse


# Rough ground ----------------------------------------------------------------------------
@pytest.mark.parametrize("roll, pitch", [(5.0, 0.0), (-5.0, 0.0), (0.0, 5.0), (0.0, -5.0),
                                         (4.0, 4.0)])
def test_ground_levelling_handles_a_tilted_rover(roll, pitch):
    scene = Vineyard(roll_deg=roll, pitch_deg=pitch, grass_height=0.08)
    result = fit(scene)
    assert_borders(result, scene)
    assert result.ground is not None
    assert math.degrees(result.ground.tilt) == pytest.approx(math.hypot(roll, pitch), abs=1.0)


def test_a_stream_reuses_the_last_ground_only_while_it_still_fits():
    """The previous plane stands in for RANSAC on the next frame; when the rover rolls the
    old plane fails the test and the new ground is found as from scratch."""
    fitter = RowFitter()
    level, rolled = Vineyard(grass_height=0.08), Vineyard(roll_deg=5.0, grass_height=0.08)
    first = fitter.fit(vineyard_cloud(level))
    again = fitter.fit(vineyard_cloud(level, seed=1))
    assert math.degrees(again.ground.tilt) == pytest.approx(0.0, abs=0.5)
    assert again.ground.offset == pytest.approx(first.ground.offset, abs=0.02)
    after_roll = fitter.fit(vineyard_cloud(rolled))
    fresh = RowFitter().fit(vineyard_cloud(rolled))
    assert math.degrees(after_roll.ground.tilt) == pytest.approx(5.0, abs=1.0)
    assert after_roll.ground.slope_y == pytest.approx(fresh.ground.slope_y, abs=1e-3)
    assert_borders(after_roll, rolled)


@pytest.mark.parametrize("roll, pitch", [(5.0, 0.0), (0.0, 5.0)])
def test_without_levelling_the_same_tilt_breaks_the_fit(roll, pitch):
    """Guards the scene above: it must really need the levelling (the paper has none)."""
    scene = Vineyard(roll_deg=roll, pitch_deg=pitch, grass_height=0.08)
    result = fit(scene, RowFitterConfig(ground_levelling=False))
    left, right = true_borders(scene)
    errors = [abs(found.intercept - truth.intercept) + abs(found.angle - truth.angle)
              for found, truth in ((result.left_border, left), (result.right_border, right))
              if found is not None]
    assert result.status is not RowStatus.OK or max(errors) > 0.1


@pytest.mark.parametrize("scene", [
    Vineyard(ground=False),
    Vineyard(pergola=True, half_width=1.96, canopy_bottom=0.8, canopy_top=2.3,
             canopy_density=0.9, post_spacing=5.0),
], ids=["no_ground_visible", "pergola"])
def test_levelling_does_not_change_scenes_it_cannot_help(scene):
    levelled = fit(scene)
    plain = fit(scene, RowFitterConfig(ground_levelling=False))
    assert levelled.status is plain.status is RowStatus.OK
    for a, b in ((levelled.left_border, plain.left_border),
                 (levelled.right_border, plain.right_border)):
        assert abs(a.intercept - b.intercept) <= 0.03
        assert abs(a.angle - b.angle) <= math.radians(0.5)


def test_ground_estimate_refuses_a_steep_or_missing_plane():
    search = RowFitterConfig().ground_search
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 6, 500), rng.uniform(-3, 3, 500)
    steep = np.column_stack([x, y, 0.5 * x - 1.0])
    assert estimate_ground(steep, search) is None
    assert estimate_ground(np.zeros((0, 3)), search) is None
    flat = np.column_stack([x, y, 0.02 * y + 0.01])
    plane = estimate_ground(flat, search)
    assert plane is not None and plane.slope_y == pytest.approx(0.02, abs=1e-3)


# Obstacles and noise ---------------------------------------------------------------------
def test_obstacle_in_the_row_is_reported_and_does_not_drag_a_border():
    box = Box(x=3.0, y=0.35, size=(0.4, 0.4, 0.6))
    scene = Vineyard(obstacles=(box,))
    result = fit(scene)
    assert_borders(result, scene)
    points = result.obstacle_points
    assert points.shape[1] == 3 and len(points) >= 10
    assert np.all(np.abs(points[:, 0] - box.x) <= 0.5 * box.size[0] + 0.06)
    assert np.all(np.abs(points[:, 1] - box.y) <= 0.5 * box.size[1] + 0.06)
    assert np.all(points[:, 2] <= box.size[2] + 0.06)
    assert result.stage_counts["obstacle_points"] == len(points)


def test_obstacle_on_the_centre_line_still_fits():
    scene = Vineyard(obstacles=(Box(x=2.5, y=0.0, size=(0.3, 0.6, 0.8)),))
    result = fit(scene)
    assert_borders(result, scene)
    assert len(result.obstacle_points) >= 10


def _block(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float],
           step: float = 0.01) -> np.ndarray:
    """A solid block of points, as a shoot or a box face fills its voxels."""
    axes = [np.arange(low, high + 1e-9, step) for low, high in (x, y, z)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(
        np.float32)


def _near(points: np.ndarray, x: tuple[float, float], y: tuple[float, float]) -> int:
    return int(np.count_nonzero((points[:, 0] >= x[0] - 0.05) & (points[:, 0] <= x[1] + 0.05)
                                & (points[:, 1] >= y[0] - 0.05) & (points[:, 1] <= y[1] + 0.05)))


# Left border at y = 0.91: a shoot 0.18 m into the row at canopy height, the same block low
# down (something standing beside the canopy), and one deep in the row at canopy height.
SHOOT_X, SHOOT_Y = (2.0, 2.3), (0.73, 0.89)
DEEP_Y = (0.45, 0.6)


def test_shoots_hanging_from_a_border_are_not_obstacles():
    scene = Vineyard()
    shoot = _block(SHOOT_X, SHOOT_Y, (0.9, 1.2))
    result = RowFitter().fit(np.concatenate([cloud(scene), shoot]))
    assert_borders(result, scene)
    assert _near(result.obstacle_points, SHOOT_X, SHOOT_Y) == 0
    # Without the foliage test (obstacle_clearance alone, as before) it is an obstacle.
    everything = RowFitter(RowFitterConfig(foliage_band=0.0)).fit(
        np.concatenate([cloud(scene), shoot]))
    assert _near(everything.obstacle_points, SHOOT_X, SHOOT_Y) >= 10


@pytest.mark.parametrize("y, z", [(SHOOT_Y, (0.15, 0.45)), (DEEP_Y, (0.9, 1.2))],
                         ids=["standing_beside_the_border", "hanging_deep_in_the_row"])
def test_what_stands_beside_a_border_or_hangs_deep_in_the_row_is_an_obstacle(y, z):
    scene = Vineyard()
    block = _block(SHOOT_X, y, z)
    result = RowFitter().fit(np.concatenate([cloud(scene), block]))
    assert_borders(result, scene)
    assert _near(result.obstacle_points, SHOOT_X, y) >= 10


def test_flying_pixels_are_filtered_out():
    scene = Vineyard()
    rng = np.random.default_rng(3)
    specks = np.column_stack([rng.uniform(1.5, 5.5, 25), rng.uniform(-0.5, 0.5, 25),
                              rng.uniform(0.4, 1.6, 25)]).astype(np.float32)
    points = np.concatenate([cloud(scene), specks])
    filtered = RowFitter().fit(points)
    assert_borders(filtered, scene)
    assert len(filtered.obstacle_points) == 0
    unfiltered = RowFitter(RowFitterConfig(noise_std_ratio=1e6)).fit(points)
    assert len(unfiltered.obstacle_points) >= 20


@pytest.mark.parametrize("dense", [True, False])
def test_neighbour_counts_match_brute_force(dense):
    box = RowFitterConfig().crop_box
    lattice = VoxelLattice.over(box, 0.05, 2)
    rng = np.random.default_rng(0)
    index = np.column_stack([rng.integers(0, n // 4, 3000) for n in lattice.shape]).T
    _, ny, nz = lattice.padded_shape
    padded = index + lattice.padding
    keys = (padded[0] * ny + padded[1]) * nz + padded[2]
    voxels = voxelise(keys, lattice)
    if not dense:
        voxels = dataclasses.replace(voxels, occupancy=None)
    counts = neighbour_counts(voxels, lattice)
    assert counts.max() >= 5  # dense enough for the sums to mean something
    occupied = {tuple(v) for v in lattice.indices(voxels.keys).T}
    span = range(-2, 3)
    for position, count in list(zip(lattice.indices(voxels.keys).T, counts, strict=True))[:300]:
        expected = sum((position[0] + a, position[1] + b, position[2] + c) in occupied
                       for a in span for b in span for c in span) - 1
        assert count == expected


def test_fine_voxels_on_a_coarser_grid_still_fit():
    """2 cm voxels: a lattice too big to hold densely, projected onto the 5 cm grid."""
    scene = Vineyard(rover_offset=0.2)
    result = fit(scene, RowFitterConfig(voxel_size=0.02, grid_resolution=0.05))
    assert_borders(result, scene)


def test_statistical_keep_drops_the_low_tail_only():
    scores = np.array([20] * 50 + [19, 21] * 10 + [0])
    keep = statistical_keep(scores, 2.0, higher_is_worse=False)
    assert not keep[-1] and keep[:-1].all()
    assert statistical_keep(np.array([5.0]), 2.0, higher_is_worse=False).all()


# Lanes and margins -----------------------------------------------------------------------
def test_centre_lane_is_the_borders_moved_in_by_the_margin():
    result = fit(Vineyard(), RowFitterConfig(safety_margin=0.3))
    lane = result.lane
    assert lane.left.intercept == pytest.approx(result.left_border.shifted(-0.3).intercept)
    assert lane.right.intercept == pytest.approx(result.right_border.shifted(0.3).intercept)
    assert lane.width_at(0.0) == pytest.approx(result.row_width - 0.6, abs=0.02)


@pytest.mark.parametrize("mode", [LaneMode.LEFT, LaneMode.RIGHT])
def test_half_row_lanes(mode):
    result = fit(Vineyard(), RowFitterConfig(lane_mode=mode, safety_margin=0.2))
    middle = middle_line(result.left_border, result.right_border)
    lane = result.lane
    if mode is LaneMode.LEFT:
        assert lane.left.intercept == pytest.approx(result.left_border.shifted(-0.2).intercept)
        assert lane.right.intercept == pytest.approx(middle.shifted(0.2).intercept)
        assert lane.middle.y_at(3.0) > middle.y_at(3.0)
    else:
        assert lane.left.intercept == pytest.approx(middle.shifted(-0.2).intercept)
        assert lane.right.intercept == pytest.approx(result.right_border.shifted(0.2).intercept)
        assert lane.middle.y_at(3.0) < middle.y_at(3.0)


def test_lane_mode_accepts_its_parameter_string():
    assert RowFitterConfig(lane_mode="right").lane_mode is LaneMode.RIGHT


# Statuses --------------------------------------------------------------------------------
@pytest.mark.parametrize("points", [np.zeros((0, 3), np.float32), sky_only(),
                                    np.full((500, 3), np.nan)],
                         ids=["empty", "sky_only", "all_nan_float64"])
def test_clouds_without_points_are_blind_not_empty(points):
    """No valid point at all is a sensor that cannot see (a fault that stops the rover),
    not the empty view of a row end (which lets it coast out)."""
    result = RowFitter().fit(points)
    assert result.status is RowStatus.BLIND
    assert result.lane is None and result.left_border is None
    assert result.stage_counts["valid"] == 0
    camera = RowFitter().fit_camera(points, MOUNT.matrix())
    assert camera.status is RowStatus.BLIND


def test_rows_beyond_the_region_of_interest_are_an_empty_view():
    result = fit(Vineyard(rows_start=7.0, next_rows=False))
    assert result.status is RowStatus.EMPTY_VIEW
    assert result.view_fraction < 0.2


def test_open_field_is_an_empty_view():
    result = fit(Vineyard(left_row=False, right_row=False, next_rows=False))
    assert result.status is RowStatus.EMPTY_VIEW


@pytest.mark.parametrize("scene", [
    Vineyard(row_angle_deg=90.0, half_width=1.2),
    Vineyard(row_angle_deg=90.0, half_width=2.5, rover_offset=1.0),
    Vineyard(row_angle_deg=-75.0, half_width=1.2),
], ids=["wall_ahead", "wall_far", "steep_rows"])
def test_rows_across_the_view_are_near_perpendicular(scene):
    result = fit(scene)
    assert result.status is RowStatus.NEAR_PERPENDICULAR
    assert result.lane is None


def test_one_side_missing_is_synthesised_from_the_nominal_width():
    scene = Vineyard(right_row=False, next_rows=False)
    config = RowFitterConfig(nominal_row_width=1.82)
    result = fit(scene, config)
    assert result.status is RowStatus.ONE_SIDE_MISSING
    assert result.synthesised_side == "right"
    left, right = true_borders(scene)
    assert_line_near(result.left_border, left)
    assert_line_near(result.right_border, right, "synthesised right border")
    assert result.lane is not None


def test_a_headland_turn_forgets_the_width_and_remembers_none():
    """The supervisor's phase reaches the fitter: in a turn no width is remembered, and
    each change of phase forgets it, so the next row starts from its own fits."""
    fitter = RowFitter()
    assert fitter.fit(cloud(Vineyard())).status is RowStatus.OK
    assert fitter.last_row_width is not None
    fitter.set_in_row(False)
    assert fitter.last_row_width is None
    assert fitter.fit(cloud(Vineyard())).status is RowStatus.OK
    assert fitter.last_row_width is None
    fitter.set_in_row(True)
    narrow = Vineyard(half_width=0.5)
    assert fitter.fit(cloud(narrow)).status is RowStatus.OK
    assert fitter.last_row_width == pytest.approx(2.0 * narrow.half_width, abs=0.1)
    fitter.set_in_row(True)  # no change of phase: the width stays
    assert fitter.last_row_width == pytest.approx(2.0 * narrow.half_width, abs=0.1)


def test_one_side_missing_uses_the_remembered_row_width():
    two_sided = Vineyard(half_width=1.21)
    one_sided = dataclasses.replace(two_sided, left_row=False, next_rows=False)
    fitter = RowFitter()
    assert fitter.fit(cloud(two_sided)).status is RowStatus.OK
    assert fitter.last_row_width == pytest.approx(2.42, abs=0.05)
    result = fitter.fit(cloud(one_sided))
    assert result.status is RowStatus.ONE_SIDE_MISSING and result.synthesised_side == "left"
    assert_line_near(result.left_border, true_borders(one_sided)[0], "remembered left border")
    fitter.reset()
    forgetful = fitter.fit(cloud(one_sided))
    assert abs(forgetful.left_border.intercept - true_borders(one_sided)[0].intercept) > 0.5


def test_no_row_when_nothing_tall_enough_is_in_view():
    scene = Vineyard(left_row=False, right_row=False, next_rows=False,
                     obstacles=(Box(2.0, 0.0, (0.1, 0.1, 0.5)),))
    result = fit(scene, RowFitterConfig(min_point_fraction=0.0))
    assert result.status is RowStatus.NO_ROW
    assert result.lane is None


@pytest.mark.parametrize("points", [np.zeros((10, 2)), np.zeros(30), np.array([["a"] * 3])])
def test_malformed_clouds_are_invalid_input(points):
    assert RowFitter().fit(points).status is RowStatus.INVALID_INPUT


def test_bad_transform_is_invalid_input():
    matrix = np.eye(4)
    matrix[0, 3] = np.nan
    assert RowFitter().fit_camera(cloud(Vineyard()), matrix).status is RowStatus.INVALID_INPUT


# Camera frame, baseline, bookkeeping -----------------------------------------------------
def test_camera_frame_fit_equals_base_frame_fit():
    scene = Vineyard(row_angle_deg=7.0, rover_offset=0.2)
    base = RowFitter().fit(cloud(scene))
    camera = RowFitter().fit_camera(cloud(scene, "camera"), MOUNT.matrix())
    assert_borders(camera, scene)
    assert camera.status is base.status is RowStatus.OK
    for a, b in ((camera.left_border, base.left_border),
                 (camera.right_border, base.right_border)):
        assert a.intercept == pytest.approx(b.intercept, abs=0.01)
        assert a.slope == pytest.approx(b.slope, abs=0.003)
    assert camera.stage_counts["valid"] == base.stage_counts["valid"]
    assert abs(camera.stage_counts["cropped"] - base.stage_counts["cropped"]) <= 10


@pytest.mark.parametrize("scene", [
    Vineyard(),
    Vineyard(row_angle_deg=10.0, rover_offset=0.3, depth_noise=True),
    Vineyard(missing_left=(3,), obstacles=(Box(3.0, -0.3),)),
    Vineyard(roll_deg=5.0, grass_height=0.08),
], ids=["straight", "angled_noisy", "gap_obstacle", "rolled"])
def test_fast_path_agrees_with_the_papers_literal_order(scene):
    fast = RowFitter().fit(cloud(scene))
    literal = baseline_fit(cloud(scene))
    assert fast.status is literal.status is RowStatus.OK
    for a, b in ((fast.left_border, literal.left_border),
                 (fast.right_border, literal.right_border)):
        assert abs(a.intercept - b.intercept) <= 0.05
        assert abs(a.angle - b.angle) <= math.radians(1.0)
    assert fast.view_fraction == pytest.approx(literal.view_fraction, abs=0.01)
    if scene.obstacles:
        assert len(fast.obstacle_points) > 0 and len(literal.obstacle_points) > 0


@pytest.mark.parametrize("mount", [CameraMount(pitch=0.25, z=0.6),
                                   CameraMount(x=0.1, y=0.05, z=0.3, pitch=-0.1, yaw=0.05)],
                         ids=["pitched_down_high", "offset_yawed_low"])
def test_other_camera_mounts(mount):
    scene = Vineyard(row_angle_deg=5.0, rover_offset=0.2, depth_noise=True)
    points = vineyard_cloud(scene, seed=2, frame="camera", mount=mount)
    assert_borders(RowFitter().fit_camera(points, mount.matrix()), scene)


def test_baseline_camera_frame_matches_its_base_frame():
    scene = Vineyard()
    camera = baseline_fit_camera(cloud(scene, "camera"), MOUNT.matrix())
    base = baseline_fit(cloud(scene))
    assert camera.status is base.status is RowStatus.OK
    assert camera.left_border.intercept == pytest.approx(base.left_border.intercept, abs=0.01)


def test_counts_and_times_cover_every_stage():
    result = RowFitter().fit_camera(cloud(Vineyard(), "camera"), MOUNT.matrix())
    for stage in ("levelling", "transform", "crop", "voxel", "filter", "grid", "borders",
                  "lines"):
        assert result.stage_times[stage] >= 0.0
    assert result.stage_times["total"] >= sum(
        value for key, value in result.stage_times.items() if key != "total") * 0.99
    counts = result.stage_counts
    assert counts["input"] >= counts["valid"] >= counts["cropped"] >= counts["voxels"]
    assert counts["voxels"] >= counts["filtered"] > 0


# Obstacle memory ---------------------------------------------------------------------------
def _box_points(x: float, y: float) -> np.ndarray:
    """Voxel-like points of a 0.3 m box at (x, y), 0.15-0.4 m high."""
    return _block((x - 0.15, x + 0.15), (y - 0.15, y + 0.15), (0.175, 0.375), step=0.05)


def _camera_sees(points: np.ndarray, mount: CameraMount = MOUNT) -> np.ndarray:
    """The D455's own coverage: 87 x 58 degrees, nothing nearer than 0.4 m."""
    optical = (points - mount.matrix()[:3, 3]) @ mount.matrix()[:3, :3]
    depth = optical[:, 2]
    return ((depth >= 0.4) & (np.abs(optical[:, 0]) <= math.tan(math.radians(43.5)) * depth)
            & (np.abs(optical[:, 1]) <= math.tan(math.radians(29.0)) * depth))


def _drive(memory: ObstacleMemory, truth: np.ndarray, steps: int, step: float):
    """Drive straight on `step` metres per frame; each frame holds what the camera sees."""
    outputs = []
    for _ in range(steps):
        truth = truth - np.array([step, 0.0, 0.0])
        outputs.append(memory.update(truth[_camera_sees(truth)], (step, 0.0, 0.0)))
    return truth, outputs


def _covers(output: np.ndarray, truth: np.ndarray) -> bool:
    """Every true point has a reported point within a millimetre."""
    if not len(truth):
        return True
    if not len(output):
        return False
    gaps = np.linalg.norm(truth[:, None, :] - output[None, :, :], axis=2).min(axis=1)
    return bool(np.all(gaps < 1e-3))


def test_memory_keeps_an_obstacle_the_camera_lost_up_close():
    memory = ObstacleMemory(MOUNT.matrix())
    box = _box_points(1.4, 0.3)
    assert _camera_sees(box).all()
    memory.update(box, (0.0, 0.0, 0.0))
    # Approach until the box is inside the minimum range: no frame holds any of it then.
    truth, outputs = _drive(memory, box, 9, 0.1)
    assert not _camera_sees(truth).any()
    assert all(_covers(out, truth + np.array([0.1 * (8 - k), 0.0, 0.0]))
               for k, out in enumerate(outputs))
    # Beside the rover the box stays; once 0.6 m behind base_link it is passed and dropped.
    truth, outputs = _drive(memory, truth, 5, 0.1)
    assert abs(truth[:, 0].mean()) < 1e-6 and _covers(outputs[-1], truth)
    truth, outputs = _drive(memory, truth, 9, 0.1)
    assert len(outputs[-1]) == 0 and len(memory.points) == 0


def test_memory_of_a_parked_rover_does_not_pile_up_copies():
    memory = ObstacleMemory(MOUNT.matrix())
    # Seen by the camera, but at the edge of its view where the memory cannot tell it is
    # still there: a parked rover reports these points every frame and keeps every copy.
    edge = np.array([[x, y, 0.3] for x in (1.0, 1.05, 1.1) for y in (-0.78, -0.8)])
    assert not memory.visible(edge).any()
    for _ in range(30):
        memory.update(edge, (0.0, 0.0, 0.0))
    assert len(memory.points) == len(edge)


def test_memory_follows_a_turn():
    memory = ObstacleMemory(MOUNT.matrix())
    post = _block((-0.02, 0.02), (0.48, 0.52), (0.2, 0.6), step=0.04)  # beside, to the left
    memory.update(post, (0.0, 0.0, 0.0))
    turned = memory.update(np.zeros((0, 3)), (0.0, 0.0, math.pi / 2))  # a quarter turn left
    # Now straight ahead, 0.5 m away: still too close for the camera, still remembered.
    np.testing.assert_allclose(turned[:, 0], post[:, 1], atol=1e-6)
    np.testing.assert_allclose(turned[:, 1], -post[:, 0], atol=1e-6)
    np.testing.assert_allclose(turned[:, 2], post[:, 2], atol=1e-6)


def test_memory_forgets_what_is_seen_gone_or_far_or_unknown():
    box = _box_points(1.4, 0.3)
    memory = ObstacleMemory(MOUNT.matrix())
    memory.update(box, (0.0, 0.0, 0.0))
    truth, outputs = _drive(memory, box, 8, 0.1)
    assert _covers(outputs[-1], truth)
    # Backing off, the camera would see the box again: frames without it mean it has gone.
    assert len(memory.update(np.zeros((0, 3)), (-0.8, 0.0, 0.0))) == 0
    # Without motion information nothing is guessed.
    memory.update(box, (0.0, 0.0, 0.0))
    _drive(memory, box, 8, 0.1)
    assert len(memory.update(np.zeros((0, 3)), None)) == 0
    # What is far ahead will be seen again on the way in and is not remembered.
    memory.update(_box_points(3.0, 0.0), (0.0, 0.0, 0.0))
    assert len(memory.points) == 0


def test_memory_drifts_out_and_can_be_switched_off():
    box = _box_points(1.4, 0.3)
    post = _block((0.28, 0.32), (0.58, 0.62), (0.2, 0.6), step=0.04)  # beside the camera
    memory = ObstacleMemory(MOUNT.matrix(), ObstacleMemoryConfig(max_travel=0.5))
    memory.update(post, (0.0, 0.0, 0.0))
    assert not _camera_sees(post).any()
    outputs = _drive(memory, post, 3, 0.2)[1]
    assert len(outputs[1]) == len(post) and len(outputs[2]) == 0  # 0.6 m dead-reckoned
    # A frame without a row moves the memory but adds nothing to it.
    memory = ObstacleMemory(MOUNT.matrix())
    memory.update(box, (0.0, 0.0, 0.0), remember=False)
    assert len(memory.points) == 0
    off = ObstacleMemory(MOUNT.matrix(), ObstacleMemoryConfig(enabled=False))
    off.update(box, (0.0, 0.0, 0.0))
    assert len(_drive(off, box, 9, 0.1)[1][-1]) == 0


@pytest.mark.parametrize("field, value", [("min_range", 0.0), ("horizontal_fov_deg", 180.0),
                                          ("max_travel", float("nan")), ("enabled", 1)])
def test_bad_memory_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ObstacleMemory(MOUNT.matrix(), ObstacleMemoryConfig(**{field: value}))


# Configuration ---------------------------------------------------------------------------
def test_paper_defaults():
    config = RowFitterConfig()
    assert (config.voxel_size, config.z_min, config.z_max, config.min_point_fraction,
            config.safety_margin, config.lane_mode) == (0.05, 0.15, 2.0, 0.2, 0.3,
                                                        LaneMode.CENTRE)
    config.validate()


@pytest.mark.parametrize("field, value", [
    ("voxel_size", 0.0), ("voxel_size", float("nan")), ("z_max", 0.1), ("x_max", -1.0),
    ("min_point_fraction", 1.5), ("safety_margin", -0.1), ("max_line_angle_deg", 95.0),
    ("lane_mode", "diagonal"), ("noise_neighbours", 0), ("noise_neighbours", 2.5),
    ("min_border_cells", 1), ("grid_resolution", 0.0001), ("ground_max_tilt_deg", 60.0),
    ("noise_std_ratio", 0.0), ("ground_levelling", "yes"), ("z_min", "0.15"),
    ("grid_resolution", 0.02), ("ground_hypotheses", True), ("obstacle_clearance", -1.0),
    ("foliage_band", -0.1), ("foliage_height", float("inf")),
])
def test_bad_config_names_the_field(field, value):
    config = dataclasses.replace(RowFitterConfig(), **{field: value})
    with pytest.raises(ValueError, match=field):
        config.validate()
    with pytest.raises(ValueError, match=field):
        RowFitter(config)


def test_every_field_says_why_it_exists():
    for item in dataclasses.fields(RowFitterConfig):
        assert len(item.metadata.get("description", "")) > 30, item.name


# Property: any plausible row geometry ------------------------------------------------------
@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(angle=st.floats(-15.0, 15.0), offset=st.floats(-0.4, 0.4),
       half_width=st.floats(0.8, 1.4), seed=st.integers(0, 1000))
def test_any_plausible_row_fits(angle, offset, half_width, seed):
    scene = Vineyard(row_angle_deg=angle, rover_offset=offset, half_width=half_width,
                     depth_noise=True)
    result = RowFitter().fit(vineyard_cloud(scene, seed=seed))
    assert_borders(result, scene)


# Bench -----------------------------------------------------------------------------------
def test_bench_reports_both_pipelines_on_its_synthetic_frame():
    from vineyard_nav.tools.benchmarks import bench_perception

    frame = bench_perception.synthetic_frame(424, 240, seed=0)
    assert frame.shape == (424 * 240, 3) and frame.dtype == np.float32
    matrix = bench_perception.SYNTHETIC_MOUNT.matrix()
    assert RowFitter().fit_camera(frame, matrix).status is RowStatus.OK
    result = bench_perception.run({"424x240": [frame]}, matrix, RowFitterConfig(), repeats=1)
    block = result["resolutions"]["424x240"]
    for path in ("fast", "baseline"):
        assert block[path]["total"]["p95_ms"] >= block[path]["total"]["median_ms"] > 0.0
        assert "filter" in block[path]["stages"]
    assert block["ratio_median"] > 1.0
    assert block["line_difference"]["compared"] == 2
    assert block["line_difference"]["intercept_max_m"] <= 0.05
    table = bench_perception.format_table(result)
    assert "424x240" in table and "literal / fast" in table


def test_points_at_the_crop_bounds_never_index_past_the_lattice():
    """float32 coordinates just under an upper bound can round onto it once shifted into
    lattice units; a live row detector crashed on one (IndexError in the grid)."""
    from vineyard_nav.core.voxel_filter import StageTimer, crop_to_voxel_keys

    fitter = RowFitter()
    lattice, box = fitter._lattice, fitter._box
    rng = np.random.default_rng(3)
    count = 100_000
    points = np.column_stack([rng.uniform(box.x_min, box.x_max, count),
                              rng.uniform(box.y_min, box.y_max, count),
                              rng.uniform(box.z_min, box.z_max, count)]).astype(np.float32)
    for axis, high in enumerate((box.x_max, box.y_max, box.z_max)):
        points[axis::3, axis] = np.nextafter(np.float32(high), np.float32(-np.inf))
    for shift in rng.uniform(-1e-5, 0.0, size=(40, 3)):  # stay just under the bounds
        matrix = np.eye(4)
        matrix[:3, 3] = shift
        keys = crop_to_voxel_keys(points, matrix, lattice, False, StageTimer()).keys
        columns = lattice.columns(keys)
        nx, ny, _ = lattice.shape
        assert columns[0].min() >= 0 and columns[0].max() < nx
        assert columns[1].min() >= 0 and columns[1].max() < ny
        assert keys.max() < lattice.cells
