"""The passage test: no plan swerves past a cluster the rover does not fit beside."""

from __future__ import annotations

import numpy as np
import pytest

from corridor_loop import StraightCorridor, move, world_to_rover
from vineyard_nav.core.geometry import Lane, LaneMode, Line, apply_safety_margin, lane_for_mode
from vineyard_nav.core.nmpc_config import FallbackKind, NmpcConfig, VelocityLimits
from vineyard_nav.core.nmpc_controller import NmpcController
from vineyard_nav.core.nmpc_passage import NO_PASSAGE, STOP_SHORT, find_passage

# The Jackal at 1.0 m/s as config/jackal.yaml and config/jackal_fast.yaml set it up.
FAST = NmpcConfig(horizon=32, limits=VelocityLimits(0.0, 1.0, 0.5), obstacle_clearance=0.28,
                  footprint_circles=2, footprint_length=0.508, max_wall_time=10.0)
NEEDED = FAST.safety_margin + FAST.obstacle_radius  # between a point and a raw border
# Raw borders of a 1.5 m row (the canopy 0.55 m either side of the centre line), a 2.5 m row,
# and the open headland.
NARROW = Lane(Line(0.0, 0.55), Line(0.0, -0.55))
WIDE = Lane(Line(0.0, 1.05), Line(0.0, -1.05))
HEADLAND = Lane(Line(0.0, 2.0), Line(0.0, -2.0))


def block(ahead: float, lateral: float, width: float, depth: float = 0.3) -> np.ndarray:
    """A box's obstacle voxels (5 cm pitch) from `ahead` metres on, centred at `lateral`,
    each voxel column as the row detector sends it: one point per height."""
    columns = [(x, y) for x in np.arange(ahead, ahead + depth + 1e-9, 0.05)
               for y in np.arange(lateral - 0.5 * width, lateral + 0.5 * width + 1e-9, 0.05)]
    return np.repeat(np.array(columns), 4, axis=0)


# ------------------------------------------------------------------ the geometry


def test_a_worker_on_the_centre_line_of_a_narrow_lane_closes_it():
    passage = find_passage(FAST, block(1.6, 0.0, 0.45), NARROW)
    assert passage.blocked
    assert passage.depth == pytest.approx(1.6)
    assert passage.room == pytest.approx(0.55 - 0.225, abs=0.03)
    assert passage.needed == pytest.approx(NEEDED)
    assert passage.status().startswith(NO_PASSAGE)
    # The stop line spans the row from border to border in front of the worker.
    assert np.allclose(passage.wall[:, 0], 1.6)
    assert passage.wall[:, 1].min() == pytest.approx(-0.55)
    assert passage.wall[:, 1].max() == pytest.approx(0.55)
    assert np.diff(passage.wall[:, 1]).max() <= FAST.obstacle_radius / 6.0 + 1e-9


@pytest.mark.parametrize("spare, blocked", [(0.03, False), (-0.03, True)])
def test_the_room_beside_a_box_decides_against_r_plus_rho(spare, blocked):
    """A 0.3 m box whose right face leaves R + rho + spare to the right border."""
    face = -0.55 + NEEDED + spare
    passage = find_passage(FAST, block(2.0, face + 0.15, 0.3), NARROW)
    assert passage.blocked is blocked


def test_a_chain_of_boxes_closes_the_lane_where_neither_does_alone():
    left, right = block(2.0, 0.3, 0.3), block(2.3, -0.3, 0.3)
    assert not find_passage(FAST, left, NARROW).blocked
    assert not find_passage(FAST, right, NARROW).blocked
    assert find_passage(FAST, np.vstack((left, right)), NARROW).blocked
    # Far enough apart along the row, the rover weaves between them.
    assert not find_passage(FAST, np.vstack((left, block(3.5, -0.3, 0.3))), NARROW).blocked


def test_wide_lanes_the_headland_and_no_borders_leave_a_passage():
    crate = block(2.0, 0.0, 0.4, 0.4)
    assert not find_passage(FAST, crate, HEADLAND).blocked
    assert not find_passage(FAST, crate, None).blocked
    assert not find_passage(FAST, block(2.0, 0.5, 0.4), WIDE).blocked


def test_points_beside_or_behind_the_footprint_do_not_close_the_lane():
    assert not find_passage(FAST, block(-1.0, 0.0, 0.45), NARROW).blocked
    assert not find_passage(FAST, block(0.0, 0.0, 0.45, 0.1), NARROW).blocked


def test_on_a_bend_the_borders_are_the_bent_lines():
    """A box 0.3 m left of the straight centre line at 3 m leaves room on its right; on a
    row bending 0.3 m to the left by then it stands on the centre line and closes it."""
    box = block(3.0, 0.3, 0.4)
    assert not find_passage(FAST, box, NARROW).blocked
    assert find_passage(FAST, box, NARROW, bend=0.3 / 3.0**2).blocked


# ------------------------------------------------------------------ the NMPC


def drive(obstacles_at, corridor: StraightCorridor, steps: int, speed: float = 1.0):
    """Close the loop at 10 Hz on a straight row, obstacles (world frame) given per time;
    returns the poses and the NMPC's results."""
    controller = NmpcController(FAST)
    pose, command = (0.0, 0.0, 0.0), (speed, 0.0)
    poses, results = [pose], []
    for step in range(steps):
        borders = corridor.borders(pose)
        lane = apply_safety_margin(lane_for_mode(borders.left, borders.right, LaneMode.CENTRE),
                                   FAST.safety_margin)
        points = world_to_rover(obstacles_at(0.1 * step), pose)
        result = controller.step(lane, borders, points,
                                 previous_command=command if step == 0 else None)
        command = result.command
        pose = move(pose, *command, 0.1)
        poses.append(pose)
        results.append(result)
    return np.array(poses), results


def test_a_worker_stepping_into_a_narrow_lane_is_stopped_for_not_swerved_around():
    """At 1.0 m/s a worker walks in from the left canopy 3.2 m ahead and stands on the centre
    line. While they walk in there is room on the right and the plan starts to pass; once
    they stand in the lane the plan used to keep passing them through the right canopy
    (the keep-in constraint is soft), 0.5 m right of the centre line."""
    def worker(time: float) -> np.ndarray:
        return block(3.2, max(0.0, 1.0 - time / 1.5), 0.45)

    poses, results = drive(worker, StraightCorridor(1.1), 60)
    reach = FAST.obstacle_radius + max(FAST.circle_offsets)
    assert poses[:, 0].max() < 3.2 - reach + 0.02  # never closer to the worker than rho
    assert np.abs(poses[:, 1]).max() < 0.55 - FAST.safety_margin  # inside the keep-in band
    assert any(result.status.startswith(NO_PASSAGE) for result in results)
    # After the stop it drives on up to them, rather than standing for good far off (a
    # failed start from the swerving plan used to be retried at every step).
    stopped = min(index for index, result in enumerate(results)
                  if result.status.startswith(NO_PASSAGE))
    assert poses[-1, 0] > poses[stopped + 1, 0] + 0.5


def test_before_a_crate_across_the_lane_the_rover_brakes_smoothly_short_of_the_stop_line():
    """The travel reward ends STOP_SHORT before the stop line: from 1.0 m/s the speed falls
    step after step to rest there, with converged solves. An unbounded reward pressed the
    plan onto the line's constraints: the speed dropped to a quarter 2.8 m before the crate
    and rose again."""
    crate = block(4.0, 0.0, 0.45)
    poses, results = drive(lambda time: crate, StraightCorridor(1.1), 100)
    speeds = np.array([result.command[0] for result in results])
    assert np.diff(speeds).max() < 0.02
    touching = 4.0 - FAST.obstacle_radius - max(FAST.circle_offsets)
    assert touching - 3.0 * STOP_SHORT < poses[-1, 0] < touching - 0.5 * STOP_SHORT
    assert speeds[-1] < 0.05
    assert all(result.fallback is FallbackKind.NONE for result in results)


@pytest.mark.parametrize("name, corridor, box", [
    ("crate beside the exit line in the headland", StraightCorridor(4.0),
     block(3.0, 0.3, 0.4, 0.4)),
    ("box at the side of a 2.5 m row", StraightCorridor(2.1), block(3.0, 0.5, 0.4)),
    ("box at the side of a 1.5 m row", StraightCorridor(1.1), block(3.0, 0.3, 0.3)),
])
def test_where_the_rover_fits_beside_an_obstacle_it_passes_it(name, corridor, box):
    poses, results = drive(lambda time: box, corridor, 60)
    assert poses[-1, 0] > box[:, 0].max() + 0.5, name
    assert not any(result.status.startswith(NO_PASSAGE) for result in results), name
    assert sum(result.fallback is FallbackKind.STOP for result in results) <= 2, name
    distance = np.linalg.norm(poses[:, None, :2] - box[None, :, :], axis=2).min()
    assert distance > FAST.obstacle_radius - 0.1, name


def test_a_crate_on_the_exit_line_in_the_open_headland_draws_no_stop_line():
    """Room on both sides: no stop line; whether the optimum passes it or parks in front is
    the cost's choice (on the centre line at 1.0 m/s it slows and parks)."""
    crate = block(3.0, 0.0, 0.4, 0.4)
    poses, results = drive(lambda time: crate, StraightCorridor(4.0), 30)
    assert not any(result.status.startswith(NO_PASSAGE) for result in results)
    assert any(result.fallback is FallbackKind.NONE for result in results)
    distance = np.linalg.norm(poses[:, None, :2] - crate[None, :, :], axis=2).min()
    assert distance > FAST.obstacle_radius - 0.1
