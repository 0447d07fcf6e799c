"""The guard's moving obstacles: a worker walking into the lane is swept along their walk;
standing trunks, a canopy row sliding through the view and depth noise are not."""

from __future__ import annotations

import numpy as np
import pytest

from vineyard_nav.core.moving_obstacles import (
    MovingObstacle,
    MovingObstacleConfig,
    MovingObstacleTracker,
    clusters,
)

pytestmark = pytest.mark.unit

RATE = 15.0  # the simulator's camera rate [Hz]


def box(x: float, y: float, length: float = 0.3, width: float = 0.45,
        spacing: float = 0.05) -> np.ndarray:
    """(N, 3) voxel centres filling a rectangle centred at (x, y), at leg height."""
    xs = np.arange(-0.5 * length, 0.5 * length + 1e-9, spacing) + x
    ys = np.arange(-0.5 * width, 0.5 * width + 1e-9, spacing) + y
    grid = np.array(np.meshgrid(xs, ys)).reshape(2, -1).T
    return np.column_stack([grid, np.full(len(grid), 0.3)])


def test_touching_cells_are_one_cluster_and_apart_cells_are_not():
    points = np.concatenate([box(1.0, 0.0), box(1.0, 1.0), box(3.0, -0.5)])
    found = clusters(points, 0.1)
    assert sorted(len(members) for members in found) == sorted([len(box(1.0, 0.0))] * 3)
    diagonal = np.array([[0.05, 0.05, 0.3], [0.15, 0.15, 0.3], [0.25, 0.05, 0.3],
                         [-0.05, -0.15, 0.3]])  # corner to corner, and one cell apart
    assert sorted(len(members) for members in clusters(diagonal, 0.1)) == [1, 3]


def test_a_worker_walking_toward_the_path_is_moving_at_their_speed():
    tracker = MovingObstacleTracker()
    moving = ()
    for frame in range(8):
        t = frame / RATE
        moving = tracker.update(box(2.0, 1.2 - 0.9 * t), t, (0.0, 0.0, 0.0))
    assert len(moving) == 1
    vx, vy = moving[0].velocity
    assert vy == pytest.approx(-0.9, abs=0.05) and abs(vx) < 0.05


def test_a_worker_is_followed_while_the_rover_drives_and_turns():
    """The rover's own motion is taken out: only the worker's remains."""
    tracker = MovingObstacleTracker()
    rover = np.array([0.0, 0.0, 0.0])  # world pose of base_link
    speed, turn = 1.0, 0.2
    moving = ()
    for frame in range(8):
        t = frame / RATE
        worker = np.array([3.0, 1.2 - 0.9 * t])  # in the world
        cosine, sine = np.cos(rover[2]), np.sin(rover[2])
        offset = worker - rover[:2]
        in_base = (cosine * offset[0] + sine * offset[1], -sine * offset[0] + cosine * offset[1])
        motion = (speed / RATE, 0.0, turn / RATE) if frame else None
        moving = tracker.update(box(*in_base), t, motion)
        rover = rover + np.array([speed / RATE * np.cos(rover[2]),
                                  speed / RATE * np.sin(rover[2]), turn / RATE])
    assert len(moving) == 1
    vx, vy = moving[0].velocity  # in the last view's base_link
    heading = rover[2] - turn / RATE
    world = (np.cos(heading) * vx - np.sin(heading) * vy,
             np.sin(heading) * vx + np.cos(heading) * vy)
    assert world == pytest.approx((0.0, -0.9), abs=0.08)


@pytest.mark.parametrize("seed", range(5))
def test_standing_trunks_with_depth_noise_seen_from_a_driving_rover_do_not_move(seed):
    rng = np.random.default_rng(seed)
    tracker = MovingObstacleTracker()
    trunks = [(x, side * 0.7) for x in np.arange(1.0, 4.0, 1.0) for side in (-1, 1)]
    for frame in range(40):
        t = frame / RATE
        travelled = 1.0 * t
        points = np.concatenate([box(x - travelled, y, 0.1, 0.1)
                                 + rng.normal(0.0, 0.02, (1, 3)) for x, y in trunks
                                 if x - travelled > 0.3])
        motion = (1.0 / RATE, 0.0, 0.0) if frame else None
        assert tracker.update(points, t, motion) == (), frame


def test_a_canopy_row_sliding_through_the_view_is_not_followed():
    """The visible part of a long row moves forward with the rover: it is not an object."""
    tracker = MovingObstacleTracker()
    for frame in range(20):
        t = frame / RATE
        start = 0.5 + 1.0 * t  # the view's near edge moves down the row with the rover
        row = box(start + 1.5, 0.7, length=3.0, width=0.2)
        assert tracker.update(row, t, (1.0 / RATE, 0.0, 0.0) if frame else None) == ()


def test_an_unknown_motion_restarts_every_track():
    tracker = MovingObstacleTracker()
    for frame in range(6):
        t = frame / RATE
        moving = tracker.update(box(2.0, 1.2 - 0.9 * t), t, (0.0, 0.0, 0.0))
    assert moving
    assert tracker.update(box(2.0, 0.8), 6 / RATE, None) == ()


def test_a_swept_obstacle_covers_its_path_over_the_horizon():
    walker = MovingObstacle(box(2.0, 1.0)[:, :2], (0.0, -1.0))
    swept = walker.swept(1.5, 0.05)
    assert swept[:, 1].min() == pytest.approx(1.0 - 0.225 - 1.5, abs=1e-6)
    assert swept[:, 1].max() == pytest.approx(1.0 + 0.225, abs=1e-6)
    assert np.array_equal(walker.swept(0.0, 0.05), walker.points)


def test_a_disabled_tracker_reports_nothing():
    tracker = MovingObstacleTracker(MovingObstacleConfig(enabled=False))
    for frame in range(8):
        t = frame / RATE
        assert tracker.update(box(2.0, 1.2 - 0.9 * t), t, (0.0, 0.0, 0.0)) == ()


def test_a_bad_setting_is_refused_by_name():
    with pytest.raises(ValueError, match="min_speed"):
        MovingObstacleConfig(min_speed=-1.0).validate()
