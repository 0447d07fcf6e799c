"""Multi-row missions through the whole core in simulated time, rows shortened so each run
takes seconds of simulated row: a serpentine over three lanes, a turn that skips a lane
with an operator's stop and start in the middle of it, a next lane that is not there, and
a crossing blocked by a crate. Each run is a minute or more of wall time, so one run
checks every behaviour it goes through."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from vineyard_nav.paths import scenario_file
from vineyard_nav.sim.scenario import ObstacleSettings, Scenario
from vineyard_nav.tools.evaluation.lockstep import run_lockstep
from vineyard_nav.tools.evaluation.lockstep_options import LockstepOptions
from vineyard_nav.tools.evaluation.multirow import describe_multirow

ENTRY_OFFSET = 0.10  # [m] 2 m into each new lane, the targets
ENTRY_HEADING_DEG = 5.0


def short(name: str, length: float) -> Scenario:
    scenario = Scenario.from_yaml(scenario_file(name))
    return replace(scenario, row=replace(scenario.row, length=length))


def assert_entered_well(metrics: dict) -> None:
    summary = describe_multirow("run", metrics)
    assert metrics["success"] and not metrics["collision"], summary
    assert all(abs(offset) <= ENTRY_OFFSET for offset in metrics["entry_offsets"]), summary
    assert all(abs(heading) <= ENTRY_HEADING_DEG
               for heading in metrics["entry_headings_deg"]), summary


def test_serpentine_over_three_lanes_alternates_its_turns(tmp_path):
    """A left and a right turn, each on the fitted row width and the simulator's wheel
    odometry, the NMPC again in every new lane, and the mission's picture drawn."""
    result = run_lockstep(LockstepOptions(scenario=short("serpentine_4", 5.0), time_limit=60.0,
                                          supervisor={"rows_to_traverse": 3},
                                          output=tmp_path))
    metrics = result.metrics
    summary = describe_multirow("serpentine", metrics)
    assert result.outcome == "goal_reached", summary
    assert metrics["lanes"] == [0, 1, 2], summary
    assert all(metrics["rows"][lane]["entered"] for lane in (1, 2)), summary
    assert_entered_well(metrics)
    assert metrics["rows_done"] == 3 and len(metrics["turn_times"]) == 2
    assert all(depth <= 2.5 + 0.1 for depth in metrics["turn_depths"]), summary
    assert metrics["stopped_past_end"] <= 4.0
    assert list(tmp_path.glob("*_multirow.png"))


def test_a_row_skip_paused_mid_crossing_resumes_into_the_lane_after_next():
    """The operator stops the mission for 3 s while the rover crosses the headland: the
    turn resumes where it was and still crosses two pitches."""
    result = run_lockstep(LockstepOptions(scenario=short("headland_skip", 6.0),
                                          time_limit=60.0, pause_in_phase=("crossing", 3.0)))
    metrics = result.metrics
    assert metrics["lanes"] == [0, 2], describe_multirow("skip", metrics)
    assert_entered_well(metrics)
    # Two lane pitches of 1.5 m, measured by the row fitter, not configured.
    assert abs(metrics["cross_distances"][0] - 3.0) < 0.3, metrics["cross_distances"]
    assert math.isfinite(metrics["turn_times"][0])
    # The 3 s pause less the braking into it, at the command rate's resolution.
    assert _longest_standstill_past(result.log, 6.0) >= 2.5, "the pause did not hold"


def _longest_standstill_past(log, row_end: float) -> float:
    """Longest time [s] the rover stood still, neither driving nor turning, past the row
    end (in the headland)."""
    time, linear, angular, x = (np.asarray(trace)
                                for trace in (log.time, log.linear, log.angular, log.x))
    still = (np.abs(linear) < 0.01) & (np.abs(angular) < 0.01) & (x > row_end)
    longest, start = 0.0, None
    for index, flag in enumerate(still):
        if flag and start is None:
            start = time[index]
        elif not flag and start is not None:
            longest, start = max(longest, time[index] - start), None
    return longest if start is None else max(longest, time[-1] - start)


def _bounded_stop(result, row_end: float, reason: str) -> None:
    metrics = result.metrics
    summary = describe_multirow("run", metrics)
    assert result.outcome == "turn_failed" and not metrics["success"], summary
    assert metrics["mission_failed"] and reason in metrics["mission_failed"], summary
    assert not metrics["collision"], summary
    # Never wandered: the rover's centre stayed within the depth limit past the row end
    # and within the crossing (plus the search's side steps) of the lane it left.
    x, y = np.asarray(result.log.x), np.asarray(result.log.y)
    assert x.max() <= row_end + 2.5, summary
    crossing = max(metrics["cross_distances"], default=0.0)
    assert y.min() >= -0.5 and y.max() <= crossing + 0.5, summary


def test_a_next_lane_that_is_not_there_is_searched_for_then_the_mission_stops():
    """row_skip 3 aims four pitches over, past the block's last row: open ground (the
    headland runs round the block), so the turn searches and reports the lane not found
    rather than being held by a sensor that sees past the end of the world."""
    result = run_lockstep(LockstepOptions(scenario=short("turn_left_2m", 6.0), time_limit=60.0,
                                          supervisor={"row_skip": 3}))
    _bounded_stop(result, 6.0, "next lane not found after 0.9 m of search")
    assert result.metrics["turn_depths"][0] <= 2.5 + 0.1


def test_a_crate_across_the_crossing_stops_the_turn_and_reports_it():
    scenario = short("turn_left_2m", 6.0)
    # Past row +1's end, across every crossing line the exit may choose (0.65-2.5 m past).
    crate = ObstacleSettings(id="crate", kind="box", along=7.6, lateral=1.25,
                             size=(2.0, 0.4, 0.5), colour="#9a7b4f")
    scenario = replace(scenario, obstacles=(*scenario.obstacles, crate))
    result = run_lockstep(LockstepOptions(scenario=scenario, time_limit=60.0,
                                          supervisor={"headland_blocked_timeout": 4.0}))
    _bounded_stop(result, 6.0, "held by")
