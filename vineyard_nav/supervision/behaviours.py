"""Small py_trees behaviours: each checks one thing or chooses one command source."""

from __future__ import annotations

from collections.abc import Callable

import py_trees
from py_trees.common import Status

from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.core.headland import HeadlandPhase
from vineyard_nav.core.nmpc_status import NmpcState
from vineyard_nav.supervision.coast import CoastState, coast_command, coast_reason
from vineyard_nav.supervision.context import Decision, Mission, Source, SupervisorContext

LOST_ROW = (RowStatus.NEAR_PERPENDICULAR, RowStatus.NO_ROW)


class Check(py_trees.behaviour.Behaviour):
    """SUCCESS while a predicate on the context holds, FAILURE otherwise."""

    def __init__(self, name: str, context: SupervisorContext,
                 predicate: Callable[[SupervisorContext], bool]) -> None:
        super().__init__(name)
        self.context = context
        self.predicate = predicate

    def update(self) -> Status:
        return Status.SUCCESS if self.predicate(self.context) else Status.FAILURE


class Hold(py_trees.behaviour.Behaviour):
    """Zero command, with the reason the rover is standing still."""

    def __init__(self, name: str, context: SupervisorContext,
                 reason: Callable[[SupervisorContext], str]) -> None:
        super().__init__(name)
        self.context = context
        self.reason = reason

    def update(self) -> Status:
        self.context.decision = Decision(self.name, Source.NONE, self.reason(self.context))
        return Status.RUNNING


class Drive(py_trees.behaviour.Behaviour):
    """Forward one controller; FAILURE when its command is stale, so a lower branch holds."""

    def __init__(self, name: str, context: SupervisorContext, source: Source,
                 reason: str) -> None:
        super().__init__(name)
        self.context = context
        self.source = source
        self.reason = reason

    def update(self) -> Status:
        if self.context.fresh_command(self.source) is None:
            return Status.FAILURE
        self.context.decision = Decision(self.name, self.source, self.reason)
        return Status.RUNNING


class ExitRow(py_trees.behaviour.Behaviour):
    """Coast along the tracked row through a lost view once the rover is well into the row.

    After real travel an empty or lost view is a gap or the row end, and so is a lane the
    NMPC's tracker lost while the row detector still fits one (core.nmpc_status). The
    coast drives straight at exit_speed while the rover faces along the row's direction of
    the last trusted fit, dead-reckoned since; a rover turned off it (the NMPC's last short
    fits at a ragged row end) pivots back onto it first, or stops when that direction is too
    old to trust (supervision.coast). If the row comes back the NMPC resumes; after
    exit_distance without it the row is done and the mission complete.
    """

    def __init__(self, context: SupervisorContext) -> None:
        super().__init__("exit row")
        self.context = context

    def update(self) -> Status:
        context, config = self.context, self.context.config
        # A perpendicular structure ahead while still facing along the row is the headland
        # (end posts lined up across the view), not a misalignment. Turned off the row, it
        # is a row end too while the tracked row's direction can still be pivoted onto: the
        # coast turns back onto that direction, where the fallback would align the rover
        # with whatever it sees across the ragged end (the next row through the gaps, the
        # headland), and the two would hand the rover back and forth.
        view_lost = context.row_status in (RowStatus.EMPTY_VIEW, RowStatus.NO_ROW) or (
            context.row_status is RowStatus.NEAR_PERPENDICULAR
            and (context.facing_row() or context.tracked_row_pivotable()))
        # The NMPC's tracker lost the lane while the detector still fits one: at a ragged
        # row end the detector's short fits are the next row seen through the gaps, which
        # the tracker refused for its hold distance. After real travel that is the row end
        # too (before it, the NMPC's stop stands).
        lost = view_lost or context.nmpc_lane_lost()
        # A pivot back onto the row goes on through the ragged row end's short fits (which
        # turned the rover in the first place) until the rover faces along the tracked row:
        # handing it back to the NMPC mid-pivot drives it on toward the gap. A trusted fit
        # moves the tracked row itself, and ends the pivot once the rover faces along it.
        pivoting = context.coast_realigning
        if not (lost or pivoting) or context.recovering or (
                context.row_travelled() < config.end_of_row_min_travel):
            context.coast_start = None
            context.coast_realigning = False
            return Status.FAILURE
        if not lost:
            self._coast(context)
            return Status.RUNNING if context.coast_realigning else Status.FAILURE
        if context.coast_start is None:
            context.coast_start = context.travelled
        coasted = context.travelled - context.coast_start
        # With rows to go, past the row end is out of the row: the turn's own exit drive
        # takes over from there, so the coast does not eat headland depth.
        if context.rows_remaining() and (coasted >= context.exit_distance()
                                         or context.row_end_left(coasted) <= 0.0):
            context.begin_turn(coasted)
            context.decision = Decision("headland turn", Source.HEADLAND,
                                        f"row {context.rows_done} done: turning "
                                        f"{context.turn_side().value}")
            return Status.RUNNING
        if coasted >= context.exit_distance():
            context.mission_complete = True
            context.rows_done += 1
            context.coast_start = None
            context.decision = Decision("mission complete", Source.NONE,
                                        f"end of row after {context.travelled:.1f} m")
            return Status.SUCCESS
        return self._coast(context)

    def _coast(self, context: SupervisorContext) -> Status:
        """Along the tracked row, or back onto it first (see supervision.coast)."""
        since_fit = context.since_trusted_fit()
        command = coast_command(context.tracked_row_angle(), since_fit,
                                context.trusted_heading_evidence, context.coast_realigning,
                                context.consistency,
                                context.config.exit_speed, context.config.turn_angular_speed)
        turning_back = command.state is not CoastState.COASTING
        if turning_back and not context.coast_realigning:
            context.coast_started_off = command.heading_error
        context.coast_realigning = command.state is CoastState.REALIGNING
        reason = coast_reason(command, context.coast_started_off, since_fit,
                              context.row_status.value)
        # One reason for the whole lane-lost coast, whatever the flickering row status says
        # (the node logs each change of reason).
        if (command.state is CoastState.COASTING and context.coast_start is not None
                and context.nmpc_lane_lost()):
            reason = (f"row end: the NMPC lost the lane after "
                      f"{context.coast_start - context.row_start_travelled:.1f} m, coasting "
                      "along the tracked row")
        source = Source.NONE if command.state is CoastState.STOPPED else Source.COAST
        context.note_command(Source.COAST, command.linear, command.angular, context.now)
        context.decision = Decision(self.name, source, reason)
        return Status.RUNNING


def no_passage(context: SupervisorContext) -> bool:
    """The NMPC sees an obstacle across the lane it does not fit past: nothing may drive
    past it, neither a coast nor a recovery; the rover waits for the way to clear."""
    return context.nmpc_state() is NmpcState.NO_PASSAGE


class TurnInHeadland(py_trees.behaviour.Behaviour):
    """The headland turn while one is under way: its state machine's command, or a stop
    with the reason when the next lane was not found."""

    def __init__(self, context: SupervisorContext) -> None:
        super().__init__("headland turn")
        self.context = context

    def update(self) -> Status:
        context = self.context
        turn = context.headland
        if turn is None:
            return Status.FAILURE
        if turn.phase is HeadlandPhase.FAILED:
            if not context.mission_failed and turn.report is not None:
                context.turn_reports.append(turn.report)  # what the failed turn did, too
            context.mission_failed = turn.report.reason if turn.report else "turn failed"
            context.decision = Decision("mission failed", Source.NONE, context.mission_failed)
            return Status.SUCCESS
        if not turn.active:
            if context.turn_started is not None:  # entered and aligned: the NMPC drives
                context.finish_turn()
            return Status.FAILURE
        command = turn.command()
        if not turn.active:  # the last move ended the turn
            return self.update()
        context.note_command(Source.HEADLAND, command.linear, command.angular, context.now)
        context.decision = Decision(self.name, Source.HEADLAND,
                                    f"{turn.phase.value} toward row {context.row_index + 1} "
                                    f"({context.turn_side().value})")
        return Status.RUNNING


class Recover(py_trees.behaviour.Behaviour):
    """Latch the fallback when the row is lost, near-perpendicular or far off the rover's
    heading; release when aligned.

    The latch keeps the fallback in charge through the frames where the row flickers back
    before the rover really faces it again.
    """

    def __init__(self, context: SupervisorContext) -> None:
        super().__init__("recover alignment")
        self.context = context

    def update(self) -> Status:
        context, config = self.context, self.context.config
        lost = context.row_status in LOST_ROW and context.status_streak >= (
            config.recovery_confirm_frames)
        misaligned = context.misaligned_streak >= config.recovery_confirm_frames
        if not context.recovering and (lost or misaligned):
            context.recovering = True
            self.feedback_message = (f"row {context.row_status.value}" if lost else
                                     f"row more than {config.recovery_heading_deg:g} deg off")
        row_back = context.row_status in (RowStatus.OK, RowStatus.ONE_SIDE_MISSING) and (
            context.status_streak >= config.resume_confirm_frames)
        # Aligned again after real travel with still no row ahead: the row end, not a
        # misalignment; let the exit branch coast out instead of waiting here forever.
        at_row_end = context.travelled >= config.end_of_row_min_travel
        if context.recovering and context.fallback_aligned and (row_back or at_row_end):
            context.recovering = False
            context.heading_checked = True  # the fallback has just aligned the rover
        if not context.recovering and context.misaligned_streak > 0:
            # At the start (the only time it is checked), wait the few frames that confirm
            # a misaligned row rather than let the NMPC drive off across it meanwhile.
            context.decision = Decision(self.name, Source.NONE, "confirming a misaligned row")
            return Status.RUNNING
        if not context.recovering and context.awaiting_heading_check():
            context.decision = Decision(self.name, Source.NONE,
                                        "checking the row's heading before driving")
            return Status.RUNNING
        if not context.recovering:
            return Status.FAILURE
        if context.fresh_command(Source.FALLBACK) is None:
            context.decision = Decision(self.name, Source.NONE,
                                        "fallback controller silent while recovering")
        else:
            context.decision = Decision(self.name, Source.FALLBACK,
                                        f"re-aligning with the row ({context.row_status})")
        return Status.RUNNING


def approach_requested(context: SupervisorContext) -> bool:
    return (context.mission is Mission.TRAVERSE_AND_APPROACH
            and context.approach_state in ("approaching", "holding")
            and context.now - context.approach_state_time <= context.config.input_timeout)
