"""Which obstacle points a stage constrains: spread over a face, so a plan cannot slide past."""

from __future__ import annotations

import numpy as np
import pytest

from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.core.nmpc_config import FallbackKind, NmpcConfig, VelocityLimits
from vineyard_nav.core.nmpc_controller import NmpcController
from vineyard_nav.core.nmpc_obstacles import (
    SELECTION_SPACING_SHARE,
    footprint_distances,
    obstacle_radii,
    reachable_points,
    select_obstacles,
    spread_nearest,
)
from vineyard_nav.core.nmpc_plan import cold_guess

# The Jackal at 1.0 m/s as config/jackal.yaml and config/jackal_fast.yaml set it up.
FAST = NmpcConfig(horizon=32, limits=VelocityLimits(0.0, 1.0, 0.5), obstacle_clearance=0.28,
                  footprint_circles=2, footprint_length=0.508, max_wall_time=10.0)


def crate_face(ahead: float) -> np.ndarray:
    """A 0.4 m wide crate's obstacle voxels (5 cm pitch) `ahead` metres in front, each voxel
    column as the row detector sends it: one point per height, the same x, y."""
    columns = [(ahead + depth, lateral) for depth in (0.0, 0.05, 0.1)
               for lateral in np.arange(-0.18, 0.23, 0.05)]
    return np.repeat(np.array(columns), 6, axis=0)


def row_end_lane() -> tuple[Lane, Lane]:
    """Borders of a 1.5 m row's last metres as fitted there: slightly opening on one side."""
    borders = Lane(Line(0.039, 0.527), Line(0.003, -0.553))
    lane = Lane(Line(0.039, 0.227), Line(0.005, -0.257))
    return lane, borders


def test_a_stage_holds_distinct_points_spread_over_a_face():
    points = crate_face(3.1)
    states = cold_guess((0.0, 0.0), FAST.limits, FAST, 1).states[1:]
    distances = footprint_distances(FAST, states, points)
    chosen = spread_nearest(distances, points, FAST.obstacles_per_stage,
                            SELECTION_SPACING_SHARE * FAST.obstacle_radius)
    spacing = SELECTION_SPACING_SHARE * FAST.obstacle_radius
    for stage in chosen:
        picked = points[stage]
        gaps = np.linalg.norm(picked[:, None] - picked[None, :], axis=2)
        assert np.all(gaps[~np.eye(len(stage), dtype=bool)] > spacing)
    # The nearest point of each stage is always among them.
    nearest = np.argmin(distances, axis=1)
    assert np.all(np.any(chosen == nearest[:, None], axis=1))


def test_more_slots_than_spread_points_take_the_nearest_left():
    points = np.array([[2.0, 0.0], [2.0, 0.0], [2.0, 0.01], [5.0, 0.0]])
    distances = np.array([[4.0, 4.0, 4.0001, 25.0]])
    chosen = spread_nearest(distances, points, 3, 0.05)
    assert chosen[0].tolist() == [0, 3, 1]


def test_selection_parameters_carry_each_point_once_per_stage():
    points = crate_face(3.1)
    radii = obstacle_radii(FAST, points)
    states = cold_guess((0.0, 0.0), FAST.limits, FAST, 1).states[1:]
    selection = select_obstacles(FAST, points, radii, states).reshape(FAST.horizon, -1, 3)
    for stage in selection:
        assert len(np.unique(stage[:, 0:2], axis=0)) == FAST.obstacles_per_stage


@pytest.mark.parametrize("ahead", [2.6, 3.1])
def test_rover_at_rest_before_a_crate_at_a_row_end_drives_up_to_it(ahead):
    """At 1.0 m/s with a crate on the centre line past a row end, the solve from rest used to
    constrain six copies of one voxel column per stage: the optimum slid beside them into
    the rest of the crate, the recheck found it there, and every step was a stop."""
    controller = NmpcController(FAST)
    lane, borders = row_end_lane()
    points = crate_face(ahead)
    result = controller.step(lane, borders, points, previous_command=(0.0, 0.0))
    assert result.fallback is FallbackKind.NONE, result.status
    assert result.command[0] > 0.05
    trajectory = result.trajectory
    radius = FAST.obstacle_radius
    offsets = np.array(FAST.circle_offsets)
    for x, y, heading in trajectory[1:]:
        centres = np.column_stack((x + offsets * np.cos(heading), y + offsets * np.sin(heading)))
        distance = np.linalg.norm(centres[:, None] - points[None, :], axis=2).min()
        assert distance >= radius - 1e-3
    # It stops before the crate: no plan passes it inside the row.
    assert trajectory[-1, 0] < ahead


def test_reachable_points_keep_each_column_once_and_in_order():
    points = np.vstack([crate_face(3.1), [[40.0, 0.0]]])
    reachable = reachable_points(FAST, points, FAST.limits)
    assert len(reachable) == len(points[:-1]) // 6
    assert len(np.unique(reachable, axis=0)) == len(reachable)
    assert np.array_equal(reachable, points[:-1:6])

