"""The row-direction consistency gate: a short fit the row could not have produced is
refused, a real bend is followed, and the row end still ends the row."""

from __future__ import annotations

import math

import numpy as np

from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.core.lane_tracking import (
    LaneTracker,
    LaneTrackerConfig,
    lane_in_frame,
)
from vineyard_nav.core.nmpc_config import NmpcConfig
from vineyard_nav.core.row_consistency import (
    ROW_MAX_CURVATURE,
    ConsistencyLimits,
    RowConsistencyGate,
    Verdict,
    heading_limit,
)
from vineyard_nav.core.row_following import RowFollower, RowFrameInput

HALF_WIDTH = 0.9
STEP = 0.4 / 15.0  # [m] driven between two frames at 0.4 m/s, 15 Hz


def lane(angle: float = 0.0, offset: float = 0.0) -> Lane:
    slope = math.tan(angle)
    return Lane(Line(slope, offset + HALF_WIDTH), Line(slope, offset - HALF_WIDTH))


def drive(tracker: LaneTracker, distance: float) -> None:
    tracker.predict((distance, 0.0, 0.0), distance / 0.4)


def limits() -> ConsistencyLimits:
    return ConsistencyLimits(ROW_MAX_CURVATURE, math.radians(8.0), 0.2, 3.0, 2.0)


def test_a_row_cannot_turn_55_degrees_within_a_metre():
    """The limit is the fitter's largest bend over the metres driven and seen, plus a fit's
    wobble: a metre each way is far short of 55 degrees."""
    assert math.degrees(heading_limit(limits(), 1.0, 1.0)) < 25.0
    gate = RowConsistencyGate(limits())
    assert gate.judge(lane(), lane(math.radians(55.0)), seen_length=1.0) is Verdict.HELD
    # The same jump on a long stretch of row is the tracker's to judge, not the gate's.
    assert gate.judge(lane(), lane(math.radians(55.0)), seen_length=4.0) is Verdict.ACCEPTED


def test_a_short_fit_that_jumps_is_refused_and_the_track_holds_its_heading():
    tracker = LaneTracker()
    tracker.update(lane(), seen_length=5.0)
    for _ in range(20):  # the last plants of a ragged row end, yawed 55 deg to the left
        drive(tracker, STEP)
        estimate = tracker.update(lane(math.radians(55.0), 0.1), seen_length=1.0)
    assert estimate is not None and not tracker.lost
    assert abs(estimate.middle.angle) < 1e-9  # the blend of the old tracker moved it


def test_refused_fits_past_the_hold_distance_lose_the_lane_and_the_follower_stops():
    config = LaneTrackerConfig(consistency_hold_distance=1.0)
    follower = RowFollower(NmpcConfig(horizon=10), config)
    follower.step(RowFrameInput(lane(), lane(), np.zeros((0, 2)), 0.0, 5.0), now=0.0)
    wrong = lane(math.radians(55.0), 0.1)
    commands = []
    for index in range(1, 60):
        now = index / 15.0
        follower.note_applied(now - 1 / 15.0, 0.4, 0.0)  # 0.4 m/s: 1 m after 2.5 s
        result = follower.step(RowFrameInput(wrong, wrong, np.zeros((0, 2)), now, 1.0), now)
        commands.append(result.command)
    assert follower.lane_tracker.lost
    assert commands[-1] == (0.0, 0.0)
    # A fit on enough row restarts the track and the rover drives again.
    now = 4.0
    result = follower.step(RowFrameInput(lane(), lane(), np.zeros((0, 2)), now, 5.0), now)
    assert not follower.lane_tracker.lost and result.command[0] > 0.0


def test_a_real_bend_seen_on_short_stretches_is_followed():
    """A row of 10 m radius (tighter than any vineyard's), seen only on 1 m stretches: each
    frame's fit turns a little further, within the bend the row can make, so every one is
    accepted and blended (the track turns toward the row at the short fits' small gain)."""
    radius = 10.0
    tracker = LaneTracker()
    tracker.update(lane(), seen_length=1.0)
    heading = 0.0
    for _ in range(60):  # 1.6 m of the bend
        drive(tracker, STEP)
        heading += STEP / radius
        assert tracker.update(lane(heading), seen_length=1.0) is not None
        assert tracker.gate.refused == 0
    assert tracker.estimate.middle.angle > 0.01


def test_the_row_end_still_ends_the_row():
    """At a real row end the fits shrink toward the last plants but stay along the row, so
    nothing is held; once no fit comes, the track times out as before."""
    tracker = LaneTracker()
    tracker.update(lane(), seen_length=5.0)
    for seen in np.linspace(3.0, 0.4, 30):
        drive(tracker, STEP)
        wobble = math.radians(3.0) * (1 if len(str(seen)) % 2 else -1)
        assert tracker.update(lane(wobble, 0.03), seen_length=float(seen)) is not None
    assert tracker.gate.refused == 0
    tracker.predict((0.4, 0.0, 0.0), tracker.config.timeout + 0.1)
    assert tracker.estimate is None and not tracker.lost


def test_the_prediction_moves_with_odometry_before_it_is_judged():
    """The rover turned 30 deg left since the last fit: the row now lies 30 deg to its
    right, and a fit showing that is consistent."""
    tracker = LaneTracker()
    tracker.update(lane(), seen_length=5.0)
    turned = math.radians(30.0)
    tracker.predict((0.05, 0.0, turned), 0.1)
    expected = lane_in_frame(lane(), (0.05, 0.0, turned))
    assert tracker.update(expected, seen_length=1.0) is not None
    assert tracker.gate.refused == 0


def test_after_a_second_without_fits_a_short_fit_still_cannot_turn_the_row():
    """At a ragged row end the statuses flicker to no_row for a second and the track times
    out; the first fit after it (the next row seen through a gap, 60 deg off, on 1.85 m)
    used to restart the track and the NMPC turned the rover toward the gap. It is judged
    against the dropped track, moved with the rover, as any short fit is; a fit along the
    row then restarts the track."""
    tracker = LaneTracker()
    tracker.update(lane(), seen_length=5.0)
    tracker.predict((0.4, 0.0, 0.0), tracker.config.timeout + 0.1)
    assert tracker.estimate is None
    assert tracker.update(lane(math.radians(-60.0), 1.5), seen_length=1.85) is None
    assert tracker.gate.refused == 1
    drive(tracker, STEP)
    restarted = tracker.update(lane(math.radians(2.0), 0.05), seen_length=1.85)
    assert restarted is not None and abs(restarted.middle.angle) < math.radians(3.0)
    # A fit on enough row is the row, whatever the dropped track said.
    tracker.predict((0.4, 0.0, 0.0), tracker.config.timeout + 0.1)
    assert tracker.update(lane(math.radians(40.0)), seen_length=5.0) is not None


def test_after_a_headland_turn_the_timed_out_track_judges_nothing():
    """Half a turn since the track timed out: the rover faces the next lane, a pitch over,
    and its first short fit restarts the track."""
    tracker = LaneTracker()
    tracker.update(lane(), seen_length=5.0)
    tracker.predict((0.4, 0.0, 0.0), tracker.config.timeout + 0.1)
    for _ in range(10):
        tracker.predict((0.0, 0.0, math.pi / 10), 0.2)
    assert tracker.reference is None
    assert tracker.update(lane(0.0, 1.5), seen_length=1.0) is not None
