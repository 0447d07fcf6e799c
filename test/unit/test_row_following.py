"""The NMPC node's core: lane tracking by evidence, delay compensation, reset rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from std_msgs.msg import Header

from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.core.lane_tracking import LaneTracker, LaneTrackerConfig
from vineyard_nav.core.nmpc_config import NmpcConfig
from vineyard_nav.core.row_following import RowFollower, RowFrameInput
from vineyard_nav.ros.messages import lane_to_polygon, polygon_extent, polygon_to_lane

ROW = Lane(Line(0.0, 0.45), Line(0.0, -0.45))


def shifted(lane: Lane, offset: float, slope: float = 0.0) -> Lane:
    return Lane(Line(slope, lane.left.intercept + offset),
                Line(slope, lane.right.intercept + offset))


def test_full_view_fit_moves_the_track_by_the_gain():
    tracker = LaneTracker(LaneTrackerConfig(gain=0.5))
    tracker.update(ROW)
    estimate = tracker.update(shifted(ROW, 0.1), seen_length=3.0)
    assert abs(estimate.left.intercept - 0.5) < 1e-9


def test_short_based_fit_barely_moves_the_track():
    tracker = LaneTracker(LaneTrackerConfig(gain=0.5, full_evidence_length=3.0))
    tracker.update(ROW)
    estimate = tracker.update(shifted(ROW, 0.1, slope=0.2), seen_length=1.0)
    # (1/3)^3 of the gain: about 1/27 of the way.
    assert abs(estimate.left.intercept - 0.45) < 0.003
    assert abs(estimate.left.slope) < 0.005


def test_short_based_outliers_never_restart_the_track():
    tracker = LaneTracker(LaneTrackerConfig(outlier_distance=0.2, outlier_limit=3))
    tracker.update(ROW)
    for _ in range(10):
        estimate = tracker.update(shifted(ROW, 0.6), seen_length=0.8)
    assert estimate == ROW
    for _ in range(3):
        estimate = tracker.update(shifted(ROW, 0.6), seen_length=3.0)
    assert abs(estimate.left.intercept - 1.05) < 1e-9


def test_polygon_spans_the_seen_stretch_and_keeps_the_lines():
    message = lane_to_polygon(ROW, Header(frame_id="base_link"), x_near=0.8, x_far=2.3)
    assert polygon_extent(message) == (0.8, 2.3)
    lane = polygon_to_lane(message)
    assert abs(lane.left.intercept - 0.45) < 1e-6 and abs(lane.right.slope) < 1e-6
    assert polygon_extent(lane_to_polygon(None, Header())) is None


def follower(**changes) -> RowFollower:
    return RowFollower(NmpcConfig(horizon=10, **changes))


def test_no_row_frame_keeps_the_tracks_and_stale_input_forgets_them():
    row_follower = follower()
    frame = RowFrameInput(ROW, ROW, np.zeros((0, 2)), stamp=0.0, seen_length=3.0)
    result = row_follower.step(frame, now=0.0)
    assert result.success and 0.0 < result.command[0] <= row_follower.config.limits.linear_max
    row_follower.reset(keep_tracks=True)
    assert row_follower.lane_tracker.estimate is not None
    row_follower.reset()
    assert row_follower.lane_tracker.estimate is None


def test_delay_compensation_moves_the_lane_by_the_applied_motion():
    """A frame 0.5 s old, taken while the rover drove 0.4 m/s turning left: the row lies
    further right and turned clockwise in the rover's frame now."""
    row_follower = follower()
    row_follower.note_applied(0.0, 0.4, 0.2)
    frame = RowFrameInput(ROW, None, np.zeros((0, 2)), stamp=0.0)
    lane, _, _ = row_follower._current_row(frame, now=0.5)
    assert lane.left.slope < -0.05
    assert lane.left.intercept < 0.45


def test_row_curvature_is_measured_from_the_tracked_lane_and_odometry():
    """Driving the centre of a 12 m radius row, the tangents the fitter hands on turn with
    the rover; the follower measures the row's curvature from them, to bend the lane."""
    radius, speed = 12.0, 0.4
    row_follower = follower(curvature_window=1.5)
    tangent = Line(math.tan(0.4 / radius), radius - math.sqrt(radius**2 - 0.16)
                   - 0.4 * math.tan(0.4 / radius))
    lane = Lane(Line(tangent.slope, tangent.intercept + 0.45),
                Line(tangent.slope, tangent.intercept - 0.45))
    for index in range(80):
        now = 0.1 * index
        row_follower.note_applied(now, speed, speed / radius)
        row_follower._current_row(RowFrameInput(lane, None, np.zeros((0, 2)), stamp=now), now)
    assert row_follower.bend_estimator.curvature() == pytest.approx(1.0 / radius, rel=0.05)
    row_follower.reset()
    assert row_follower.bend_estimator.curvature() == 0.0
