"""The supervisor learns the NMPC's own state: a lane the NMPC lost after real travel is the
row end (the coast along the tracked row takes over), no passage holds, and a stale or
unknown state changes nothing."""

import math

import numpy as np
import pytest

from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.core.nmpc_config import FallbackKind, NmpcResult
from vineyard_nav.core.nmpc_status import NmpcState, nmpc_state, parse_nmpc_state, result_state
from vineyard_nav.core.pose import integrate_pose
from vineyard_nav.core.row_following import lane_lost_stop
from vineyard_nav.supervision.context import Source, SupervisorContext
from vineyard_nav.supervision.tree import Supervisor

pytestmark = pytest.mark.unit

DT = 1 / 15


def _result(status: str, fallback: FallbackKind = FallbackKind.NONE) -> NmpcResult:
    return NmpcResult((0.0, 0.0), np.zeros((3, 3)), status, fallback is FallbackKind.NONE, 5,
                      0.01, fallback)


@pytest.mark.parametrize(("status", "fallback", "state"), [
    ("Solve_Succeeded", FallbackKind.NONE, NmpcState.TRACKING),
    ("Maximum_WallTime_Exceeded", FallbackKind.CAPPED_ITERATE, NmpcState.TRACKING),
    ("degraded:Solve_Succeeded", FallbackKind.NONE, NmpcState.TRACKING),
    ("Infeasible_Problem_Detected", FallbackKind.SHIFTED_PLAN, NmpcState.SOLVER_FALLBACK),
    ("Restoration_Failed", FallbackKind.STOP, NmpcState.SOLVER_FALLBACK),
    ("lane lost: fits inconsistent with the tracked row", FallbackKind.STOP,
     NmpcState.LANE_LOST),
    ("no passage: obstacle across the lane at 2.1 m", FallbackKind.STOP,
     NmpcState.NO_PASSAGE),
    ("No passage past the crate", FallbackKind.NONE, NmpcState.NO_PASSAGE),
])
def test_the_classifier_reads_the_status_prefixes_before_the_fallback(status, fallback, state):
    assert nmpc_state(status, fallback) is state
    assert result_state(_result(status, fallback)) is state


def test_the_trackers_lost_stop_is_lane_lost_and_no_frame_is_no_lane():
    assert result_state(lane_lost_stop(10)) is NmpcState.LANE_LOST
    assert result_state(None) is NmpcState.NO_LANE


def test_the_topic_value_round_trips_and_an_unknown_one_is_unknown():
    for state in NmpcState:
        assert parse_nmpc_state(state.value) is state
    assert parse_nmpc_state("exploded") is None
    assert parse_nmpc_state("") is None


class Rover:
    """The supervisor with the forwarded command integrated into its travel and turn, fed a
    row status and an NMPC state per frame as the node and the lock-step loop feed it."""

    def __init__(self) -> None:
        self.supervisor = Supervisor(SupervisorContext())
        self.context = self.supervisor.context
        self.context.start()
        self.now = 0.0
        self.command = (0.0, 0.0)

    def frame(self, status=RowStatus.OK, nmpc_state=NmpcState.TRACKING, heading=None,
              evidence=0.0, nmpc=(0.4, 0.0)):
        self.now += DT
        context = self.context
        context.note_row_status(status, self.now)
        context.note_row_heading(heading, evidence)
        context.note_command(Source.NMPC, *nmpc, self.now)
        if nmpc_state is not None:
            context.note_nmpc_state(nmpc_state, self.now)
        decision, _ = self.supervisor.tick(self.now)
        fresh = (context.fresh_command(decision.source)
                 if decision.source is not Source.NONE else None)
        self.command = (fresh.linear, fresh.angular) if fresh is not None else (0.0, 0.0)
        context.travelled += max(self.command[0], 0.0) * DT
        context.note_motion(integrate_pose((0.0, 0.0, 0.0), *self.command, DT))
        return decision

    def along_the_row(self, metres: float) -> None:
        while self.context.travelled < metres:
            self.frame(heading=0.0, evidence=5.0)

    def lane_lost(self, frames: int, status=RowStatus.OK):
        """The NMPC's stop on a lost lane while the detector still fits one (the next row
        seen through the gaps: short fits, none trusted)."""
        return [self.frame(status, NmpcState.LANE_LOST, nmpc=(0.0, 0.0))
                for _ in range(frames)]


def test_a_lane_lost_after_real_travel_is_the_row_end():
    """The measured failure: the detector keeps reporting a lane, the NMPC's tracker has lost
    it and stops. The old supervisor forwarded the NMPC's stop until the time limit; now the
    row-end coast takes over once the loss is confirmed, and the row completes."""
    rover = Rover()
    rover.along_the_row(17.5)
    confirm = rover.context.config.recovery_confirm_frames
    decisions = rover.lane_lost(confirm - 1)
    assert all(d.source is Source.NMPC for d in decisions)  # one answer ends no row
    assert rover.command == (0.0, 0.0)
    decision = rover.lane_lost(1)[0]
    assert decision.behaviour == "exit row" and decision.source is Source.COAST
    assert decision.reason == ("row end: the NMPC lost the lane after 17.5 m, coasting "
                               "along the tracked row")
    assert rover.command == pytest.approx((rover.context.config.exit_speed, 0.0))
    start = rover.context.travelled
    for _ in range(400):
        decision = rover.lane_lost(1)[0]
        if rover.context.mission_complete:
            break
    assert rover.context.mission_complete, decision
    assert rover.context.travelled - start == pytest.approx(rover.context.exit_distance(),
                                                            abs=0.05)


def test_the_lane_lost_coast_goes_along_the_tracked_row_not_the_rovers_heading():
    """The NMPC turned the rover toward a gap before its tracker gave up: the coast pivots
    back onto the tracked row first, as at every row end."""
    rover = Rover()
    rover.along_the_row(10.0)
    rover.context.note_motion((0.0, 0.0, math.radians(-40.0)))
    decisions = rover.lane_lost(rover.context.config.recovery_confirm_frames)
    assert decisions[-1].source is Source.COAST
    assert decisions[-1].reason.endswith("re-aligning")
    assert rover.command[0] == 0.0 and rover.command[1] > 0.0


def test_no_row_frames_between_the_lost_answers_keep_the_loss():
    """At a ragged row end the statuses flicker to no_row: those frames have no NMPC answer
    (no lane) and keep the tracker's lost state, so the coast goes on through the flicker
    instead of stopping on every fitted frame."""
    rover = Rover()
    rover.along_the_row(10.0)
    rover.lane_lost(rover.context.config.recovery_confirm_frames)
    reasons = set()
    for _ in range(30):
        for decision in (rover.frame(RowStatus.NO_ROW, NmpcState.NO_LANE, nmpc=(0.0, 0.0)),
                         rover.lane_lost(1)[0]):
            assert decision.source is Source.COAST
            assert rover.command[0] > 0.0
            reasons.add(decision.reason)
    assert len(reasons) == 1  # one log line through the flicker


def test_a_lane_lost_before_real_travel_stays_the_nmpcs_stop():
    rover = Rover()
    rover.along_the_row(1.0)
    for decision in rover.lane_lost(30):
        assert decision.source is Source.NMPC and decision.behaviour == "traverse row"
    assert rover.command == (0.0, 0.0)


def test_the_nmpc_finding_the_lane_again_takes_over_from_the_coast():
    rover = Rover()
    rover.along_the_row(10.0)
    rover.lane_lost(5)
    assert rover.context.decision.source is Source.COAST
    decision = rover.frame(RowStatus.OK, NmpcState.TRACKING, heading=0.0, evidence=5.0)
    assert decision.source is Source.NMPC and rover.command == (0.4, 0.0)


@pytest.mark.parametrize("status", [RowStatus.OK, RowStatus.EMPTY_VIEW, RowStatus.NO_ROW,
                                    RowStatus.NEAR_PERPENDICULAR])
def test_no_passage_holds_and_never_starts_a_coast_or_a_recovery(status):
    """An obstacle across the lane: whatever the row detector says (a view lost behind the
    obstacle would otherwise start the row-end coast into it, a near-perpendicular one a
    recovery), the rover holds at zero and says why."""
    rover = Rover()
    rover.along_the_row(10.0)
    for _ in range(30):
        decision = rover.frame(status, NmpcState.NO_PASSAGE, nmpc=(0.0, 0.0))
        assert decision.behaviour == "no passage" and decision.source is Source.NONE
        assert "waiting for the way ahead to clear" in decision.reason
        assert rover.command == (0.0, 0.0)
    assert not rover.context.recovering and rover.context.coast_start is None
    assert not rover.context.mission_complete


def test_no_passage_stops_a_coast_under_way():
    rover = Rover()
    rover.along_the_row(10.0)
    rover.frame(RowStatus.EMPTY_VIEW, NmpcState.NO_LANE)
    assert rover.context.decision.source is Source.COAST
    decision = rover.frame(RowStatus.EMPTY_VIEW, NmpcState.NO_PASSAGE)
    assert decision.behaviour == "no passage" and rover.command == (0.0, 0.0)


def test_a_stale_or_missing_nmpc_state_is_unknown():
    """No state, or one older than input_timeout, is today's behaviour: the NMPC's command
    is forwarded, and nothing moves on the state alone."""
    rover = Rover()
    rover.along_the_row(10.0)
    rover.lane_lost(5)
    assert rover.context.decision.source is Source.COAST
    # The NMPC falls silent on nmpc/status; its (zero) commands still arrive.
    timeout = rover.context.config.input_timeout
    frames = math.ceil(timeout / DT) + 1
    for _ in range(frames):
        decision = rover.frame(RowStatus.OK, None, nmpc=(0.0, 0.0))
    assert rover.context.nmpc_state() is None
    assert decision.source is Source.NMPC and rover.command == (0.0, 0.0)
    stale = Rover()
    stale.along_the_row(10.0)
    stale.context.note_nmpc_state(NmpcState.NO_PASSAGE, stale.now - 2 * timeout)
    assert stale.frame(RowStatus.OK, None).source is Source.NMPC
    unknown = Rover()
    unknown.along_the_row(10.0)
    for _ in range(5):
        decision = unknown.frame(RowStatus.OK, None, nmpc=(0.0, 0.0))
        unknown.context.note_nmpc_state(parse_nmpc_state("exploded"), unknown.now)
    assert decision.source is Source.NMPC and unknown.command == (0.0, 0.0)
