"""The supervisor's ROS-free inputs and reports: what one row/borders message notes in the
context, when the commands flow, and the figures on /diagnostics."""

import math

import pytest

from vineyard_nav.core.geometry import Lane, Line, RowStatus
from vineyard_nav.ros.diagnostics import ForwardLatencies
from vineyard_nav.supervision.context import Source, SupervisorContext
from vineyard_nav.supervision.status_report import guard_status, mission_status


def test_borders_note_the_width_the_heading_and_the_row_end():
    context = SupervisorContext()
    context.start()
    context.note_row_status(RowStatus.OK, 0.0)
    borders = Lane(Line(0.1, 0.9), Line(0.1, -0.9))
    context.note_borders(borders, (0.5, 4.5))
    assert context.row_width == pytest.approx(1.8 / math.hypot(1.0, 0.1))
    assert context.trusted_heading == pytest.approx(borders.middle.angle)
    assert context.row_end_ahead() == pytest.approx(4.5)


def test_borders_without_lane_change_nothing_of_the_row():
    context = SupervisorContext()
    context.start()
    context.note_row_status(RowStatus.NO_ROW, 0.0)
    context.note_borders(None, None)
    assert context.row_width is None
    assert context.trusted_heading is None
    assert context.row_seen_until is None


def test_commands_flow_only_while_a_mission_runs():
    context = SupervisorContext()
    assert not context.mission_running()
    context.start()
    assert context.mission_running()
    context.mission_failed = "the next lane not found"
    assert not context.mission_running()


def test_mission_status_carries_the_progress_and_the_behaviour():
    context = SupervisorContext()
    context.start()
    values = mission_status(context, commands_sent=7)
    assert values["commands_sent"] == 7
    assert values["source"] == Source.NONE.value
    assert values["mission_row_index"] == 0 and values["mission_failed"] == ""
    assert "mission_mission_complete" not in values


def test_guard_status_before_any_view_is_blind_and_unbounded():
    values = guard_status(None, None, blocked=False, odometry_fresh=False,
                          odometry_rejected=2, frames_skipped=0, now=1.0)
    assert values["guard_state"] == "none" and values["guard_view_blind"] is True
    assert math.isinf(values["guard_view_age_s"])
    assert values["motion_source"] == "commands" and values["odometry_rejected"] == 2


def test_latencies_count_from_capture_and_from_publication():
    latencies = ForwardLatencies()
    latencies.note_publication(1_000_000_000, 1.02)
    latencies.note_forwarded(1.05, 1_000_000_000, 1.0)
    latencies.note_forwarded(2.05, 2_000_000_000, 2.0)  # never published: capture only
    assert latencies.capture.summary()[0] == pytest.approx(50.0)
    assert len(latencies.pipeline) == 1
    assert latencies.pipeline.summary()[0] == pytest.approx(30.0)
