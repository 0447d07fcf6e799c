"""A blocked lane stays blocked across a turn on the spot, a reset and a flickering detector,
and opens again once the frames see the place empty."""

from __future__ import annotations

import math

import numpy as np
import pytest

from corridor_loop import StraightCorridor, world_to_rover
from vineyard_nav.core.geometry import LaneMode, apply_safety_margin, lane_for_mode
from vineyard_nav.core.nmpc_config import NmpcConfig, VelocityLimits
from vineyard_nav.core.nmpc_controller import NmpcController
from vineyard_nav.core.nmpc_passage import NO_PASSAGE, LaneFrame, find_passage
from vineyard_nav.core.passage_memory import CLEAR_AFTER, PassageMemory

FAST = NmpcConfig(horizon=32, limits=VelocityLimits(0.0, 1.0, 0.5), obstacle_clearance=0.28,
                  footprint_circles=2, footprint_length=0.508, max_wall_time=10.0)
ROW = StraightCorridor(1.1)  # a 1.5 m row: the canopy 0.55 m either side of the centre line
STEP = 1.0 / 15.0  # one camera frame [s]


def crate(ahead: float = 2.0, lateral: float = 0.0, width: float = 0.4) -> np.ndarray:
    """World-frame obstacle voxels (5 cm pitch) of a box's face and top, `ahead` m on."""
    return np.array([(x, y) for x in np.arange(ahead, ahead + 0.4 + 1e-9, 0.05)
                     for y in np.arange(lateral - 0.5 * width, lateral + 0.5 * width + 1e-9,
                                        0.05)])


def view(pose, points):
    """Borders and obstacle points as the rover at `pose` gets them."""
    return ROW.borders(pose), world_to_rover(points, pose)


def lane_of(borders):
    return apply_safety_margin(lane_for_mode(borders.left, borders.right, LaneMode.CENTRE),
                               FAST.safety_margin)


# ------------------------------------------------------------------ the lane's frame


def test_the_turned_rover_judges_the_chain_and_puts_its_stop_line_across_the_lane():
    """Turned 26 deg on the spot before a crate, the stop line still lies across the lane at
    the crate's distance along it, not across the rover's heading."""
    pose = (0.0, 0.0, math.radians(26.0))
    borders, points = view(pose, crate(2.0))
    passage = find_passage(FAST, points, borders)
    assert passage.blocked
    assert passage.depth == pytest.approx(2.0, abs=0.03)  # along the lane
    wall = LaneFrame.of(ROW.borders((0.0, 0.0, 0.0))).to_lane(
        world_to_rover(passage.wall, (0.0, 0.0, -pose[2])))  # back to the world frame
    assert np.allclose(wall[:, 0], 2.0, atol=0.03)
    assert wall[:, 1].min() == pytest.approx(-0.55, abs=0.01)
    assert wall[:, 1].max() == pytest.approx(0.55, abs=0.01)


# ------------------------------------------------------------------ the memory alone


def test_the_memory_keeps_a_chain_the_turned_rover_sees_only_the_edge_of():
    memory = PassageMemory(FAST)
    borders, points = view((0.0, 0.0, 0.0), crate(2.0))
    assert memory.update(points, points, borders, 0.0, (0.0, 0.0), STEP).blocked
    # Turned 30 deg left on the spot: the camera sees only the crate's left end, which
    # leaves room on its right.
    pose = (0.0, 0.0, math.radians(30.0))
    edge = crate(2.0, 0.15, 0.1)
    borders, points = view(pose, edge)
    assert not find_passage(FAST, points, borders).blocked
    passage = memory.update(points, points, borders, 0.0, (0.0, 0.5), math.radians(30.0) / 0.5)
    assert passage.blocked
    assert passage.depth == pytest.approx(2.0, abs=0.05)


def test_the_memory_follows_the_travel_along_the_lane_and_drops_a_chain_passed():
    memory = PassageMemory(FAST)
    borders, points = view((0.0, 0.0, 0.0), crate(2.0))
    memory.update(points, points, borders, 0.0, (0.0, 0.0), STEP)
    # One second at 0.5 m/s with nothing reported (the detector lost the crate).
    pose = (0.5, 0.0, 0.0)
    borders, points = view(pose, np.zeros((0, 2)))
    passage = memory.update(points, points, borders, 0.0, (0.5, 0.0), 1.0)
    assert passage.blocked
    assert passage.depth == pytest.approx(1.5, abs=0.02)
    # Driven past it (the crate removed by hand, say): nothing is held any more.
    passage = memory.update(points, points, borders, 0.0, (1.0, 0.0), 3.0)
    assert not passage.blocked and not memory.holding


def test_an_obstacle_that_moves_away_clears_the_memory_and_a_short_gap_does_not():
    memory = PassageMemory(FAST)
    worker = crate(2.0, 0.0, 0.45)
    borders, points = view((0.0, 0.0, 0.0), worker)
    memory.update(points, points, borders, 0.0, (0.0, 0.0), STEP)
    # The detector loses them for a few frames: still blocked.
    for _ in range(int(0.5 * CLEAR_AFTER / STEP)):
        assert memory.update(np.zeros((0, 2)), np.zeros((0, 2)), borders, 0.0, (0.0, 0.0),
                             STEP).blocked
    # They come back, then step out of the lane to the left (into the canopy band, out of
    # the lane: the frames see the lane's place empty).
    memory.update(points, points, borders, 0.0, (0.0, 0.0), STEP)
    aside = world_to_rover(crate(2.0, 1.1, 0.45), (0.0, 0.0, 0.0))
    results = [memory.update(aside, aside, borders, 0.0, (0.0, 0.0), STEP).blocked
               for _ in range(int(1.5 * CLEAR_AFTER / STEP))]
    assert results[0] and not results[-1]
    assert not memory.holding


# ------------------------------------------------------------------ through the NMPC


@pytest.fixture(scope="module")
def controller() -> NmpcController:
    return NmpcController(FAST)


def step(controller, pose, points, command=(0.0, 0.0), elapsed=STEP):
    borders, points = view(pose, points)
    return controller.step(lane_of(borders), borders, points, previous_command=command,
                           elapsed=elapsed)


def test_a_reset_on_a_frame_without_a_row_keeps_the_lane_blocked(controller):
    controller.reset()
    controller.passage_memory.forget()
    pose = (0.0, 0.0, 0.0)
    assert step(controller, pose, crate(2.0)).status.startswith(NO_PASSAGE)
    controller.reset()  # a frame without a row, as the node and the row follower do it
    # The next frame has lost the crate (a ragged row end), and the rover has been turned
    # 20 deg on the spot meanwhile by a realignment.
    turned = (0.0, 0.0, math.radians(20.0))
    result = step(controller, turned, np.zeros((0, 2)))
    assert result.status.startswith(NO_PASSAGE), result.status
    # The plan stays short of the crate, whatever the heading: no swerve past it.
    reach = FAST.obstacle_radius + max(FAST.circle_offsets)
    forward = result.trajectory[:, 0] * math.cos(turned[2]) - \
        result.trajectory[:, 1] * math.sin(turned[2])
    assert forward.max() < 2.0 - reach + 0.02
    controller.passage_memory.forget()


def test_a_box_seen_in_full_that_leaves_room_reopens_the_lane_at_once():
    """A box at the side of the row whose chain with a canopy leaf lasted one frame: once the
    frames show the box whole and room beside it, the rover passes (it used to stop for it
    at 1.0 m/s in obstacle_in_row while the box stayed in view)."""
    memory = PassageMemory(FAST)
    box = crate(2.0, 0.3, 0.3)
    leaf = np.array([[2.0, 0.0], [2.1, -0.2], [2.2, -0.4]])
    borders, points = view((0.0, 0.0, 0.0), np.vstack((box, leaf)))
    assert memory.update(points, points, borders, 0.0, (0.0, 0.0), STEP).blocked
    borders, points = view((0.0, 0.0, 0.0), box)
    assert not memory.update(points, points, borders, 0.0, (0.0, 0.0), STEP).blocked
    assert not memory.holding


def test_the_row_follower_keeps_the_memory_through_a_frame_without_a_row_not_a_new_lane():
    from vineyard_nav.core.row_following import RowFollower

    follower = RowFollower(NmpcConfig(horizon=10))
    follower.controller.passage_memory.chain = np.array([[2.0, 0.0], [2.0, 0.3]])
    follower.reset(keep_tracks=True)  # a frame without a row
    assert len(follower.controller.passage_memory.chain) == 2
    follower.reset()  # stale input or a new lane: the chain belonged to the old lane
    assert len(follower.controller.passage_memory.chain) == 0
