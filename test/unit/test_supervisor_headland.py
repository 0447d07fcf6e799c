"""The supervisor's multi-row mission: the row end starts the headland turn instead of
ending the mission, the turn drives as its own source, hands over in the new lane, stops
with a reason when the lane is missing, and e-stop / stop / start work mid-turn."""

from __future__ import annotations

import math

from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.core.headland import HeadlandPhase
from vineyard_nav.core.pose import integrate_pose
from vineyard_nav.supervision.context import Source, SupervisorContext
from vineyard_nav.supervision.supervisor_config import SupervisorConfig
from vineyard_nav.supervision.tree import Supervisor

DT = 1 / 15


class Rover:
    """The supervisor ticked at 15 Hz, the forwarded command applied to a perfect rover."""

    def __init__(self, **settings) -> None:
        self.context = SupervisorContext(config=SupervisorConfig(**settings))
        self.supervisor = Supervisor(self.context)
        self.context.start()
        self.now = 0.0

    def tick(self, status=RowStatus.OK, lane=None, extent=(0.5, 1.0)):
        """One frame and tick; lane is (trusted, heading, offset) for the turn's entry."""
        context = self.context
        self.now += DT
        context.note_row_status(status, self.now)
        context.note_row_heading(0.0 if status is RowStatus.OK else None, 5.0)
        if status is RowStatus.OK:
            context.note_row_extent(extent)
        if lane is not None:
            context.note_lane(*lane)
        context.note_command(Source.NMPC, 0.4, 0.0, self.now)
        decision, _ = self.supervisor.tick(self.now)
        command = (0.0, 0.0)
        if decision.source is not Source.NONE:
            fresh = context.fresh_command(decision.source)
            command = (fresh.linear, fresh.angular) if fresh else (0.0, 0.0)
        context.travelled += max(command[0], 0.0) * DT
        context.note_motion(integrate_pose((0.0, 0.0, 0.0), *command, DT))
        return decision

    def to_row_end(self):
        """Along the row, then past the end of what the last fit saw."""
        for _ in range(150):
            self.tick()
        for _ in range(400):
            decision = self.tick(RowStatus.EMPTY_VIEW)
            if decision.source is Source.HEADLAND:
                return decision
        raise AssertionError(f"no headland turn: {self.context.decision}")

    def to_entry(self):
        for _ in range(3000):
            decision = self.tick(RowStatus.NEAR_PERPENDICULAR, lane=(False, None, None))
            if self.context.headland_phase() is HeadlandPhase.ENTERING and (
                    not self.context.headland._moves):
                return decision
        raise AssertionError(f"never entering: {self.context.decision}")


def test_one_row_still_ends_the_mission_at_the_row_end():
    rover = Rover()
    for _ in range(150):
        rover.tick()
    for _ in range(400):
        decision = rover.tick(RowStatus.EMPTY_VIEW)
        assert decision.source is not Source.HEADLAND
        if rover.context.mission_complete:
            break
    assert rover.context.mission_complete and rover.context.rows_done == 1


def test_the_row_end_of_a_two_row_mission_starts_the_turn_toward_the_first_side():
    rover = Rover(rows_to_traverse=2, first_turn="right")
    decision = rover.to_row_end()
    context = rover.context
    assert decision.behaviour == "headland turn" and not context.mission_complete
    assert context.rows_done == 1 and context.row_index == 0
    assert context.headland.report.side.value == "right"
    # The turn starts where the last fit's row ended, not after the full blind coast.
    assert context.headland.report.row_end_ahead <= 0.0
    progress = context.progress()
    assert progress["phase"] in ("exiting", "turning") and progress["rows_done"] == 1


def test_the_new_lane_found_hands_over_to_the_nmpc_and_the_next_turn_alternates():
    rover = Rover(rows_to_traverse=3, first_turn="left")
    rover.to_row_end()
    rover.to_entry()
    for _ in range(10):
        decision = rover.tick(lane=(True, 0.0, 0.0))
        if decision.source is Source.NMPC:
            break
    context = rover.context
    assert decision.source is Source.NMPC, context.decision
    assert context.row_index == 1 and context.rows_done == 1
    assert len(context.turn_times) == 1
    assert context.turn_side().value == "right"  # serpentine
    assert context.row_travelled() < 0.5  # the new row's travel starts from here


def test_a_missing_lane_stops_the_mission_with_the_reason():
    rover = Rover(rows_to_traverse=2, search_distance=0.3, search_wait_frames=2)
    rover.to_row_end()
    rover.to_entry()
    for _ in range(3000):
        decision = rover.tick(RowStatus.NO_ROW, lane=(False, None, None))
        if rover.context.mission_failed:
            break
    decision = rover.tick(RowStatus.NO_ROW, lane=(False, None, None))
    assert decision.behaviour == "mission failed" and decision.source is Source.NONE
    assert "not found" in rover.context.mission_failed
    assert rover.context.progress()["mission_failed"]
    assert [report.reason for report in rover.context.turn_reports] == [
        rover.context.mission_failed]  # the failed turn is in the record, once


def test_emergency_stop_and_stop_hold_the_turn_and_start_resumes_it():
    rover = Rover(rows_to_traverse=2)
    rover.to_row_end()
    for _ in range(40):
        rover.tick(RowStatus.NEAR_PERPENDICULAR)
    context = rover.context
    assert context.headland.active
    phase, pose = context.headland_phase(), context.headland.pose
    context.emergency_stop = True
    assert rover.tick(RowStatus.NEAR_PERPENDICULAR).source is Source.NONE
    context.emergency_stop = False  # still latched until start: the turn is held
    context.stop()
    assert rover.tick(RowStatus.NEAR_PERPENDICULAR).source is Source.NONE
    assert context.headland.pose == pose  # nothing moved while held
    context.start()
    assert context.headland_phase() is phase and context.rows_done == 1
    decision = rover.tick(RowStatus.NEAR_PERPENDICULAR)
    assert decision.source is Source.HEADLAND, decision
    rover.to_entry()
    for _ in range(10):
        if rover.tick(lane=(True, 0.0, 0.0)).source is Source.NMPC:
            break
    assert context.row_index == 1 and context.row_travelled() < 0.5


def test_a_start_after_a_failed_turn_begins_a_new_mission():
    rover = Rover(rows_to_traverse=2, search_distance=0.0, search_sweep_deg=0.0,
                  search_wait_frames=1)
    rover.to_row_end()
    rover.to_entry()
    for _ in range(100):
        rover.tick(RowStatus.NO_ROW, lane=(False, None, None))
        if rover.context.mission_failed:
            break
    assert rover.context.mission_failed
    rover.context.start()
    assert not rover.context.headland.active and rover.context.rows_done == 0
    assert not rover.context.mission_failed
    assert rover.tick().source is Source.NMPC


def test_stale_row_input_holds_the_turn():
    rover = Rover(rows_to_traverse=2)
    rover.to_row_end()
    rover.now += 1.0
    decision, _ = rover.supervisor.tick(rover.now)
    assert decision.source is Source.NONE and decision.behaviour == "no data"
    assert math.isfinite(rover.context.headland.pose[0])


def test_a_row_end_seen_far_ahead_does_not_send_the_rover_past_the_blind_coast():
    """A fit that reads the headland's hedge as more row: the exit still ends where the
    blind coast would have."""
    rover = Rover(rows_to_traverse=2)
    for _ in range(150):
        rover.tick(extent=(0.5, 6.0))
    for _ in range(400):
        if rover.tick(RowStatus.EMPTY_VIEW).source is Source.HEADLAND:
            break
    context = rover.context
    assert context.headland.report.row_end_ahead <= 0.0
    assert context.headland._exit_x <= (context.config.headland_turn_radius
                                         + context.config.headland_margin)


def test_a_hedge_read_as_more_row_still_turns_within_a_row_width_of_the_lost_view():
    """The last trusted fits rest on the end plants and on the hedge beyond them, then the
    view turns near-perpendicular (the hedge across it) for longer than
    headland_heading_travel. The coast drives straight, so it is not handed to the
    fallback, and it does not run on into the headland: the row's last plants leave the
    view within about a row width of its end."""
    rover = Rover(rows_to_traverse=2)
    context = rover.context
    context.row_width, context.row_widths = 2.0, [2.0] * 20
    for _ in range(150):
        rover.tick(extent=(0.5, 5.5))
    lost_at = context.travelled
    for _ in range(400):
        decision = rover.tick(RowStatus.NEAR_PERPENDICULAR)
        assert decision.source in (Source.COAST, Source.HEADLAND), decision
        if decision.source is Source.HEADLAND:
            break
    assert decision.source is Source.HEADLAND, decision
    reach = 2.0 + context.config.row_end_reach
    assert context.travelled - lost_at <= reach + 0.05
    assert context.headland.report.row_end_ahead <= 0.05


def test_a_turn_the_guard_holds_at_a_standstill_stops_with_the_reason():
    """An obstacle across the crossing: the guard zeroes every move, the turn fails after
    headland_blocked_timeout instead of waiting for ever; a move let through resets it."""
    rover = Rover(rows_to_traverse=2, headland_blocked_timeout=2.0)
    rover.to_row_end()
    context = rover.context
    for _ in range(10):
        rover.tick(RowStatus.NEAR_PERPENDICULAR)
        context.note_forwarded((0.25, 0.0), (0.0, 0.0), rover.now)
    context.note_forwarded((0.25, 0.0), (0.25, 0.0), rover.now)  # the way cleared a moment
    for _ in range(int(1.9 / DT)):
        rover.tick(RowStatus.NEAR_PERPENDICULAR)
        context.note_forwarded((0.25, 0.0), (0.0, 0.0), rover.now)
    assert context.headland.active and not context.mission_failed
    for _ in range(5):
        decision = rover.tick(RowStatus.NEAR_PERPENDICULAR)
        context.note_forwarded((0.25, 0.0), (0.0, 0.0), rover.now)
    decision = rover.tick(RowStatus.NEAR_PERPENDICULAR)
    assert decision.behaviour == "mission failed" and decision.source is Source.NONE
    assert "collision guard" in context.mission_failed


def test_a_turn_held_by_a_blind_sensor_stops_with_the_reason():
    """Nothing in view but a wall of foliage (or nothing at all): the sensor-blind hold
    would wait for ever in the headland; after headland_blocked_timeout the turn stops."""
    rover = Rover(rows_to_traverse=2, headland_blocked_timeout=2.0)
    rover.to_row_end()
    context = rover.context
    for _ in range(int(2.5 / DT)):
        decision = rover.tick(RowStatus.BLIND)
        assert decision.source is Source.NONE
        context.note_forwarded((0.0, 0.0), (0.0, 0.0), rover.now)
    decision = rover.tick(RowStatus.BLIND)
    assert decision.behaviour == "mission failed", decision
    assert "sensor blind" in context.mission_failed
