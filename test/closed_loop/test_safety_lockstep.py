"""Never drive blind, in simulated time through the whole core (row fitter, NMPC, supervisor
tree, collision guard, odometry): a person stepping into the lane, a blanked sensor, an
object in the headland and a lidar rover started off the row's heading."""

from __future__ import annotations

import dataclasses

import numpy as np

from vineyard_nav.paths import scenario_file
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.tools.evaluation.evaluate import lockstep_faults
from vineyard_nav.tools.evaluation.lockstep import describe, run_lockstep
from vineyard_nav.tools.evaluation.lockstep_options import LockstepOptions


def scenario_near(name: str, start_along: float, length: float | None = None) -> Scenario:
    """The scenario with the rover started further down the row and the row, if `length`
    is given, cut a few metres past the event the test is about."""
    scenario = Scenario.from_yaml(scenario_file(name))
    scenario = dataclasses.replace(scenario, start=dataclasses.replace(
        scenario.start, along=start_along))
    if length is not None:
        scenario = dataclasses.replace(scenario, row=dataclasses.replace(scenario.row,
                                                                         length=length))
    return scenario


def run(name: str, start_along: float, length: float | None = None, **options):
    """The part of the row the test is about, in a fraction of the simulated time; the
    scenario's own fault schedule unless `faults` is given."""
    options.setdefault("faults", lockstep_faults(name))
    return run_lockstep(LockstepOptions(scenario=scenario_near(name, start_along, length),
                                        **options))


# The worker steps out at 9.9 m and has walked off beyond the row by 14.9 m.
PERSON_ROW_LENGTH = 16.0


def test_a_person_stepping_into_the_lane_is_never_touched_and_the_row_is_completed():
    result = run("person_steps_out", start_along=5.0, length=PERSON_ROW_LENGTH)
    assert result.outcome == "goal_reached", describe(result)
    assert result.metrics["min_person_clearance"] > 0.05, describe(result)
    assert not result.metrics["collided"]


def test_at_one_metre_per_second_a_person_standing_in_the_lane_is_waited_for():
    """The scenario is timed for 0.4 m/s: the worker stands 1.1 m ahead of the bumper. At
    1.0 m/s the same walk ends inside the braking distance, so the trigger moves back by
    the extra 0.6 m the rover covers during the worker's 1.5 s walk: the same 1.1 m. The
    rover stops for the worker, waits while they stand, and completes the row once they
    have left."""
    from vineyard_nav.core.speed_settings import lockstep_overrides, speed_settings

    speed = 1.0
    scenario = scenario_near("person_steps_out", 5.0, PERSON_ROW_LENGTH)
    walk = 1.5  # seconds from the trigger to the worker standing on the centre line
    scenario = dataclasses.replace(
        scenario,
        people=tuple(dataclasses.replace(person, trigger_along=person.trigger_along
                                         - walk * (speed - 0.4))
                     for person in scenario.people))
    result = run_lockstep(LockstepOptions(scenario=scenario,
                                          **lockstep_overrides(speed_settings(speed))))
    assert result.outcome == "goal_reached", describe(result)
    assert result.metrics["min_person_clearance"] > 0.5, describe(result)
    assert not result.metrics["collided"]
    log = result.log  # from the first motion to the goal: a stop on the way is the wait
    waited = (np.abs(log.linear) < 0.02) & (log.progress > 7.0) & (log.progress < 9.9)
    assert np.count_nonzero(waited) * float(np.median(np.diff(log.time))) > 1.0


# The scenario's blank (every depth pixel invalid, 3 s) from 3 s after the rover first moves,
# at cruising speed, instead of the eval's 8 s: the same stop in less row.
BLANK = [(3.0, 6.0, lockstep_faults("sensor_blackout")[0][2])]


def test_a_blanked_sensor_stops_the_rover_within_half_a_metre_and_it_resumes():
    result = run("sensor_blackout", start_along=9.0, length=14.0, faults=BLANK)
    assert result.outcome == "goal_reached", describe(result)
    assert result.metrics["guard_states"].get("blind", 0) > 0
    log = result.log
    moving = np.flatnonzero(np.abs(log.linear) > 0.02)
    start = log.time[moving[0]] + BLANK[0][0]
    assert np.abs(log.linear[log.time < start]).max() > 0.3, "not cruising when blanked"
    after = log.time >= start
    still = np.flatnonzero(after & (np.abs(log.linear) < 0.02))
    assert len(still), "the rover never stopped while blind"
    blind = (log.time >= start) & (log.time <= log.time[still[0]])
    driven = float(np.sum(np.hypot(np.diff(log.x[blind]), np.diff(log.y[blind]))))
    assert driven <= 0.5, f"drove {driven:.2f} m blind"


def test_an_object_past_the_row_end_stops_the_exit_coast_before_it():
    result = run("crate_in_headland", start_along=15.0)
    assert not result.metrics["collided"], describe(result)
    assert result.metrics["min_clearance"] > 0.0, describe(result)


def test_a_lidar_rover_started_off_the_rows_heading_completes_the_row():
    """A 360-degree lidar puts most of its points outside the crop: measured over the
    crop's footprint, a frame that shows both rows is never an empty view."""
    result = run("lidar_off_heading", start_along=8.0)
    assert result.outcome == "goal_reached", describe(result)
    assert not result.metrics["collided"]
    in_row = [status for time, status in result.metrics["row_statuses"] if time < 20.0]
    assert in_row and "empty_view" not in in_row and "blind" not in in_row
