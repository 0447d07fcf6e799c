"""The whole core chained as the nodes chain it, in simulated time (deterministic, no DDS)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from closed_loop_runs import shortened
from vineyard_nav.tools.evaluation.lockstep import describe, run_lockstep
from vineyard_nav.tools.evaluation.lockstep_options import LockstepOptions


@pytest.mark.parametrize("name", ["straight_1p5", "misaligned_start"])
def test_lockstep_row_is_traversed_centred_and_smooth(name):
    result = run_lockstep(LockstepOptions(scenario=shortened(name, 8.0), time_limit=60.0))
    metrics = result.metrics
    assert result.outcome == "goal_reached", describe(result)
    assert not metrics["collided"]
    assert metrics["mae"] < 0.05, describe(result)
    assert metrics["min_clearance"] > 0.1, describe(result)
    if name == "straight_1p5":
        assert metrics["omega_std"] < 0.05, describe(result)
        assert metrics["v_avg"] > 0.3, describe(result)


def test_lockstep_is_deterministic():
    """Four simulated seconds (60 frames, each fitted and solved) compared pose by pose and
    command by command: any nondeterminism shows within them, as in a whole row's metrics."""
    options = LockstepOptions(scenario=shortened("straight_1p5", 3.0), time_limit=4.0)
    first, second = run_lockstep(options), run_lockstep(options)
    assert len(first.log.time) > 30 and np.ptp(first.log.x) > 0.5, describe(first)
    for trace in ("time", "x", "y", "yaw", "linear", "angular"):
        assert np.array_equal(getattr(first.log, trace), getattr(second.log, trace)), trace
    assert first.metrics["mae"] == second.metrics["mae"]
    assert first.metrics["omega_std"] == second.metrics["omega_std"]


def test_a_start_across_the_row_is_turned_onto_it_and_the_row_completed():
    """65 degrees off: every first frame is near-perpendicular with one border fitted, so
    the fallback has no trusted direction; it is seeded from that border instead of
    holding still for good."""
    scenario = shortened("misaligned_start", 6.0)
    across = replace(scenario, start=replace(scenario.start, heading_deg=65.0))
    result = run_lockstep(LockstepOptions(scenario=across, time_limit=60.0))
    assert result.outcome == "goal_reached", describe(result)
    assert result.metrics["min_clearance"] > 0.05, describe(result)
