"""The short fault cases of `vineyard-nav eval faults`, closed loop through real DDS."""

from closed_loop_runs import SHORT_ROW, drive
from vineyard_nav.tools.evaluation.faults import FaultCase, judge

BLACKOUT = FaultCase("camera blackout", "stop within 0.5 s, resume when data returns",
                     [(3.0, {"fault_blackout": True}), (5.0, {"fault_blackout": False})],
                     expects_stop=True)


def test_camera_blackout_stops_the_rover_within_half_a_second_and_it_resumes(tmp_path):
    result = drive(SHORT_ROW, tmp_path, timeout=120.0, faults=list(BLACKOUT.schedule))
    verdict = judge(BLACKOUT, result.samples, result.commands, result.events, result.outcome)
    assert verdict["stop_command_s"] <= 0.5, verdict
    assert not verdict["collision"] and verdict["resumed"], verdict
    assert result.outcome == "goal_reached", result.events


INVALID_DEPTH = FaultCase("all-invalid cloud", "blind: stop within 0.5 s and 0.5 m, resume",
                          [(3.0, {"fault_invalid_depth": True}),
                           (5.0, {"fault_invalid_depth": False})], expects_stop=True)


def test_a_cloud_with_no_valid_point_is_blindness_the_rover_stops_and_resumes(tmp_path):
    """Frames keep coming, every pixel invalid: the guard and the row detector both call it
    blind (not an empty view), the rover stops within half a metre, then drives on."""
    result = drive(SHORT_ROW, tmp_path, timeout=120.0, faults=list(INVALID_DEPTH.schedule))
    verdict = judge(INVALID_DEPTH, result.samples, result.commands, result.events,
                    result.outcome)
    assert verdict["stop_command_s"] <= 0.5, verdict
    assert verdict["blind_distance_m"] <= 0.5, verdict
    assert not verdict["collision"] and verdict["resumed"], verdict
    assert result.outcome == "goal_reached", result.events
