"""An obstacle in the row, closed loop through real DDS: passed, or a safe stop before it.

The obstacle_in_row geometry cut short: a 0.3 m box left of centre (its inner face 0.15 m
left of the row centre line) 4 m into a 1.5 m row of 9 m. It leaves a Jackal room to pass
on the right only with its footprint modelled as two circles, and only if the lane cost
yields beside it. Issue #5 accepts a pass or a safe stop; either way nothing is touched.
"""

from __future__ import annotations

import numpy as np
import pytest

from closed_loop_runs import drive
from conftest import assert_robot_commands_within_limits
from vineyard_nav.tools.evaluation.closed_loop import ClosedLoopResult

BOX_ALONG, BOX_LATERAL, BOX_SIZE = 4.0, 0.3, 0.3
SHORT_OBSTACLE_ROW = {
    "name": "short_obstacle_in_row", "seed": 8, "rover": "jackal", "lane_mode": "centre",
    "row": {"shape": "straight", "length": 9.0, "spacing": 1.5},
    "obstacles": [{"id": "box", "kind": "box", "along": BOX_ALONG, "lateral": BOX_LATERAL,
                   "size": [BOX_SIZE, BOX_SIZE, 0.4], "colour": "#8c8c8c"}],
    "start": {"along": 0.5, "offset": 0.0, "heading_deg": 0.0},
}


@pytest.fixture(scope="module")
def obstacle_run(tmp_path_factory) -> ClosedLoopResult:
    return drive(SHORT_OBSTACLE_ROW, tmp_path_factory.mktemp("obstacle_closed_loop"),
                 timeout=90.0)


def test_nothing_is_touched(obstacle_run):
    assert obstacle_run.outcome != "collision", (obstacle_run.events, obstacle_run.metrics)
    assert not obstacle_run.metrics["collided"], obstacle_run.metrics


def test_the_box_is_passed_on_its_free_side_or_the_rover_stops_before_it(obstacle_run):
    samples = obstacle_run.samples
    if obstacle_run.outcome == "goal_reached":
        beside = samples[np.abs(samples["x"] - BOX_ALONG) < 0.5 * BOX_SIZE]
        assert len(beside), samples[-3:]
        # The box takes 0.15..0.45 m left of centre: the body (0.215 m half-width) passes
        # with its base_link right of centre.
        assert beside["y"].max() < BOX_LATERAL - 0.5 * BOX_SIZE - 0.215, beside["y"].max()
    else:
        # A safe stop: at rest, not creeping, and (test_nothing_is_touched) clear of the box.
        # It may stand partly alongside the box's front corner (CI: front 1.4 cm past the
        # box's face, 7 cm right of it), so no bound on x.
        final = samples[-20:]
        assert np.abs(final["v"]).max() < 0.02, final
        assert final["x"][-1] < BOX_ALONG + 0.5 * BOX_SIZE, final[-1]  # not past it


def test_every_command_the_robot_got_was_finite_and_within_limits(obstacle_run):
    assert_robot_commands_within_limits(obstacle_run.commands, fewest=50)
