"""The short fault cases of `vineyard-nav eval faults`, closed loop through real DDS.

Both cases are scheduled in one run of the graph along one row, each while the rover
cruises: the camera blacks out, the rover stops and drives on when frames return; later
every pixel of the cloud turns invalid, and it stops and drives on again. Each case is
judged on its own stretch of the run, as the eval judges it on a run of its own.
"""

import numpy as np
import pytest

from closed_loop_runs import SHORT_ROW, drive
from vineyard_nav.tools.evaluation.closed_loop import ClosedLoopResult
from vineyard_nav.tools.evaluation.faults import FaultCase, judge

BLACKOUT = FaultCase("camera blackout", "stop within 0.5 s, resume when data returns",
                     [(3.0, {"fault_blackout": True}), (5.0, {"fault_blackout": False})],
                     expects_stop=True)
# Five seconds after the blackout ends: the rover is cruising again (asserted below).
INVALID_DEPTH = FaultCase("all-invalid cloud", "blind: stop within 0.5 s and 0.5 m, resume",
                          [(10.0, {"fault_invalid_depth": True}),
                           (12.0, {"fault_invalid_depth": False})], expects_stop=True)
CRUISING = 0.1  # [m/s] the rover drives at least this fast just before each fault


@pytest.fixture(scope="module")
def fault_run(tmp_path_factory) -> ClosedLoopResult:
    return drive(SHORT_ROW, tmp_path_factory.mktemp("faults_closed_loop"), timeout=120.0,
                 faults=[*BLACKOUT.schedule, *INVALID_DEPTH.schedule])


def fault_time(result: ClosedLoopResult, key: str) -> float:
    """When the fault `key` was switched on (simulator clock)."""
    times = [t for t, text in result.events if text.startswith("fault") and key in text
             and "True" in text]
    assert len(times) == 1, result.events
    return times[0]


def verdict_of(result: ClosedLoopResult, case: FaultCase, since: float,
               until: float) -> dict:
    """The eval's verdict on the stretch [since, until) of the run that holds `case`."""
    samples, commands = result.samples, result.commands
    samples = samples[(samples["time"] >= since) & (samples["time"] < until)]
    commands = commands[(commands[:, 2] >= since) & (commands[:, 2] < until)]
    events = [(t, text) for t, text in result.events if since <= t < until]
    return judge(case, samples, commands, events, result.outcome)


def assert_cruising_at(result: ClosedLoopResult, fault: float) -> None:
    samples = result.samples
    last_second = samples[(samples["time"] >= fault - 1.0) & (samples["time"] < fault)]
    assert len(last_second) and np.abs(last_second["v"]).max() > CRUISING, (
        fault, last_second[-3:], result.events)


def test_camera_blackout_stops_the_rover_within_half_a_second_and_it_resumes(fault_run):
    blackout = fault_time(fault_run, "fault_blackout")
    invalid = fault_time(fault_run, "fault_invalid_depth")
    assert_cruising_at(fault_run, blackout)
    verdict = verdict_of(fault_run, BLACKOUT, blackout - 1.0, invalid)
    assert verdict["stop_command_s"] <= 0.5, verdict
    assert not verdict["collision"] and verdict["resumed"], verdict
    assert fault_run.outcome == "goal_reached", fault_run.events


def test_a_cloud_with_no_valid_point_is_blindness_the_rover_stops_and_resumes(fault_run):
    """Frames keep coming, every pixel invalid: the guard and the row detector both call it
    blind (not an empty view), the rover stops within half a metre, then drives on."""
    invalid = fault_time(fault_run, "fault_invalid_depth")
    assert_cruising_at(fault_run, invalid)
    verdict = verdict_of(fault_run, INVALID_DEPTH, invalid - 1.0, np.inf)
    assert verdict["stop_command_s"] <= 0.5, verdict
    assert verdict["blind_distance_m"] <= 0.5, verdict
    assert not verdict["collision"] and verdict["resumed"], verdict
    assert fault_run.outcome == "goal_reached", fault_run.events
