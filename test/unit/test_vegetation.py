"""Low green vegetation in the lane is driven through; everything else stays an obstacle."""

from __future__ import annotations

import numpy as np
import pytest

from vineyard_nav.core.cloud_codec import decode_cloud, pack_rgb
from vineyard_nav.core.row_fitting import RowFitter, RowFitterConfig
from vineyard_nav.core.vegetation import excess_green, traversable, vegetation_voxels
from vineyard_nav.ros.messages import realsense_cloud
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.tools.evaluation.closed_loop import resolve_scenario

WEED_GREEN, GREY, ORANGE, BROWN = (80, 125, 45), (140, 140, 140), (255, 140, 0), (110, 90, 70)


def packed(*colours) -> np.ndarray:
    return pack_rgb(np.array(colours, dtype=np.uint8))


def test_excess_green_separates_leaves_from_boxes_posts_and_soil():
    index = excess_green(packed(WEED_GREEN, GREY, ORANGE, BROWN, (0, 0, 0)))
    assert index[0] > 0.3
    assert np.all(np.abs(index[1:]) < 0.1)


def test_a_column_is_vegetation_only_if_every_voxel_in_it_is_low_and_green():
    # Three columns: all green and low; green under a grey voxel; green but tall.
    columns = (np.array([0, 0, 1, 1, 2, 2]), np.array([0, 0, 0, 0, 0, 0]))
    heights = np.array([0.2, 0.3, 0.2, 0.3, 0.3, 0.6])
    green = np.array([0.5, 0.5, 0.5, 0.0, 0.5, 0.5])
    keep_out = traversable(columns, heights, green, threshold=0.15, max_height=0.5)
    assert keep_out.tolist() == [True, True, False, False, False, False]


@pytest.mark.parametrize("dense", [True, False])
def test_voxel_colour_is_the_mean_of_its_points(dense):
    voxel_keys = np.array([7, 3])
    point_keys = np.array([3, 7, 7, 9, 3])
    colours = packed(WEED_GREEN, GREY, GREY, WEED_GREEN, WEED_GREEN)
    slots = np.full(16, -1, dtype=np.int32) if dense else None
    means = vegetation_voxels(voxel_keys, point_keys, colours, slots)
    assert means[0] == pytest.approx(0.0, abs=1e-6)
    assert means[1] == pytest.approx(excess_green(packed(WEED_GREEN))[0])
    if dense:
        assert np.all(slots == -1)  # the scratch array is left as it was found


def test_packed_colour_follows_the_finite_rows():
    points = np.array([[1.0, 0.0, 2.0], [np.nan, 0.0, 1.0], [0.5, 0.1, 3.0]], np.float32)
    rgb = np.array([WEED_GREEN, GREY, ORANGE], np.uint8)
    cloud = decode_cloud(realsense_cloud(points, rgb, _header()), packed_colour=True)
    assert cloud.xyz.shape == (2, 3)
    assert cloud.packed_rgb.tolist() == pack_rgb(rgb[[0, 2]]).view(np.uint32).tolist()


def _header():
    from std_msgs.msg import Header

    return Header(frame_id="camera_depth_optical_frame")


def _frame(name: str):
    simulation = Simulation.from_scenario(resolve_scenario(name, 0))
    return simulation, simulation.capture()


def _fit(simulation, frame, vegetation: bool):
    fitter = RowFitter(RowFitterConfig(traversable_vegetation=vegetation))
    return fitter.fit_camera(frame.points, simulation.camera.mount.matrix(optical=True),
                             pack_rgb(frame.rgb))


def test_weeds_in_a_simulated_lane_are_dropped_only_when_asked():
    simulation, frame = _frame("slope_grass")
    kept = _fit(simulation, frame, vegetation=False)
    dropped = _fit(simulation, frame, vegetation=True)
    assert len(kept.obstacle_points) > 50  # weeds up to 0.45 m: obstacles by geometry
    assert len(dropped.obstacle_points) <= 0.1 * len(kept.obstacle_points)
    assert dropped.stage_counts["vegetation_points"] >= 0.9 * len(kept.obstacle_points)
    assert dropped.lane == kept.lane  # the lines do not depend on the obstacle test


def test_a_grey_box_in_a_simulated_lane_stays_an_obstacle():
    simulation, frame = _frame("obstacle_in_row")
    for step in range(750):  # 15 s at 0.4 m/s: the box at 8 m is about 1.5 m ahead
        state = simulation.step(0.4, 0.0, 0.02, 0.02 * step)
    assert 5.5 < state.x < 7.0
    frame = simulation.capture()
    kept = _fit(simulation, frame, vegetation=False)
    dropped = _fit(simulation, frame, vegetation=True)
    assert len(kept.obstacle_points) > 20
    assert len(dropped.obstacle_points) == len(kept.obstacle_points)
