"""Target approach closed loop through real DDS: a fruit box at the foot of the vines.

The target_box scenario cut short: one orange box on the right at 4.5 m of an 8 m, 1.5 m row
(the geometry in which the approach used to drive into the far row). The box is approached,
the rover holds beside it within 0.10 m of the stop pose, touches nothing, and finishes the
row. The stop pose is the approach's own (it narrows the stand-off in so tight a lane and logs
it); the rover's rest pose is measured on the simulator's ground truth.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from closed_loop_runs import drive
from conftest import assert_robot_commands_within_limits
from vineyard_nav.tools.evaluation.closed_loop import ClosedLoopResult

SHORT_TARGET_ROW = {
    "name": "short_target_box", "seed": 9, "rover": "jackal", "lane_mode": "centre",
    "row": {"shape": "straight", "length": 8.0, "spacing": 1.5},
    "targets": [{"id": "fruit_box_orange", "along": 4.5, "side": "right", "colour": "orange"}],
    "start": {"along": 0.5, "offset": 0.0, "heading_deg": 0.0},
}
HOLD_LOG = re.compile(r"approaching -> holding \(reached\) at stand-off ([0-9.]+) m")
# The rover is holding when it has been this still for at least this long (dwell is 3 s).
STILL_SPEED = 0.005
STILL_FOR = 2.0


@pytest.fixture(scope="module")
def target_run(tmp_path_factory) -> ClosedLoopResult:
    return drive(SHORT_TARGET_ROW, tmp_path_factory.mktemp("targets_closed_loop"),
                 timeout=100.0)


def approach_log(result: ClosedLoopResult) -> str:
    assert result.plot is not None
    return (result.plot.parent / "logs" / "target_approach.log").read_text()


def held_poses(samples: np.ndarray) -> list[np.ndarray]:
    """The stretches after the first motion in which the rover stood still long enough."""
    moving = np.flatnonzero(np.abs(samples["v"]) > 0.02)
    still = np.abs(samples["v"]) < STILL_SPEED
    still[: moving[0] if len(moving) else len(still)] = False
    edges = np.flatnonzero(np.diff(np.concatenate(([0], still.astype(int), [0]))))
    stretches = [samples[start:end] for start, end in zip(edges[::2], edges[1::2], strict=True)]
    return [s for s in stretches if s["time"][-1] - s["time"][0] >= STILL_FOR]


def test_the_box_is_approached_and_held_at_the_stop_pose_within_ten_centimetres(target_run):
    stand_offs = [float(value) for value in HOLD_LOG.findall(approach_log(target_run))]
    assert len(stand_offs) == 1, (target_run.events, stand_offs)
    # A 1.5 m row has no room for the 0.7 m nominal stand-off and R on both sides.
    assert 0.45 < stand_offs[0] < 0.7
    box = target_run.world.targets[0]
    holds = held_poses(target_run.samples)
    assert holds, target_run.events
    hold = min(holds, key=lambda stretch: abs(stretch["x"][-1] - box.x))
    # The box is on the right (y < 0): the rover stops on its left, across the row.
    stop = (box.x, box.y + stand_offs[0])
    error = math.hypot(hold["x"][-1] - stop[0], hold["y"][-1] - stop[1])
    assert error <= 0.10, (error, hold[-1], stop)
    assert abs(hold["yaw"][-1]) < math.radians(8.0), hold[-1]


def test_the_rover_touches_nothing_and_completes_the_row(target_run):
    metrics = target_run.metrics
    assert target_run.outcome == "goal_reached", (target_run.events, metrics)
    assert metrics["success"] and not metrics["collided"], metrics
    assert metrics["min_clearance"] > 0.05, metrics


def test_every_command_the_robot_got_was_finite_and_within_limits(target_run):
    assert_robot_commands_within_limits(target_run.commands, fewest=100)
