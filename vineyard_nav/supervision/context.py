"""What the supervisor knows about the world, kept apart from ROS so the tree is testable.

The node writes inputs here from its subscriptions; the behaviours read them and write one
Decision per tick. Times are seconds on one monotonic clock of the caller's choosing. The
parameters it reads are supervision.supervisor_config's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from vineyard_nav.core.geometry import Lane, RowStatus
from vineyard_nav.core.headland import (
    HeadlandPhase,
    HeadlandTurn,
    LaneObservation,
    TurnReport,
    TurnSide,
)
from vineyard_nav.core.lane_tracking import LaneTrackerConfig, tracker_consistency
from vineyard_nav.core.nmpc_status import NmpcState
from vineyard_nav.core.pose import Pose, wrap_angle
from vineyard_nav.core.row_consistency import (
    ConsistencyLimits,
    heading_consistent,
)
from vineyard_nav.supervision.coast import pivotable
from vineyard_nav.supervision.nmpc_watch import NmpcWatch
from vineyard_nav.supervision.supervisor_config import SupervisorConfig


class Mission(StrEnum):
    TRAVERSE = "traverse"
    TRAVERSE_AND_APPROACH = "traverse_and_approach"


class Source(StrEnum):
    """Which controller's command reaches the wheels; NONE means a zero command."""

    NONE = "none"
    NMPC = "nmpc"
    FALLBACK = "fallback"
    APPROACH = "approach"
    COAST = "coast"  # straight at exit_speed (or a pivot back onto the row), the supervisor's
    HEADLAND = "headland"  # the headland turn's pivots and drives, also the supervisor's own


@dataclass(frozen=True, slots=True)
class Decision:
    behaviour: str
    source: Source
    reason: str


@dataclass(slots=True)
class Command:
    linear: float
    angular: float
    received: float


LANE_EVIDENCE = 1.0  # metres of row a fit must rest on to count for the headland's entry
HELD_SPEED = 0.02  # [m/s, rad/s] a command below this in both is a standstill
MAX_ROW_WIDTHS = 600  # the last 40 s of fits at 15 Hz: the crossing's width is their median


@dataclass(slots=True)
class SupervisorContext:
    config: SupervisorConfig = field(default_factory=SupervisorConfig)
    # The lane tracker's, as configured (the supervisor node declares its parameters).
    consistency: ConsistencyLimits = field(
        default_factory=lambda: tracker_consistency(LaneTrackerConfig()))
    now: float = 0.0
    started: bool = False
    emergency_stop: bool = False
    mission: Mission = Mission.TRAVERSE
    mission_complete: bool = False
    recovering: bool = False
    row_status: RowStatus | None = None
    row_status_time: float = float("-inf")
    status_streak: int = 0  # consecutive frames with the current row status
    misaligned_streak: int = 0  # consecutive frames with the row beyond recovery_heading_deg
    heading_checked: bool = False  # a frame since start showed the row along the heading
    heading_wait_start: float | None = None  # when the start began waiting for that frame
    # The row's angle in the last fit on recovery_row_evidence of row, and travelled then.
    trusted_heading: float | None = None
    trusted_heading_travelled: float = float("-inf")
    trusted_heading_evidence: float = 0.0  # metres of row that fit rested on
    turned: float = 0.0  # [rad] the rover's heading change by odometry, for the above
    trusted_heading_turned: float = 0.0  # turned at that fit
    travelled: float = 0.0  # metres of forwarded forward motion since start
    row_width: float | None = None  # between the inner borders of the last two-sided fit [m]
    coast_start: float | None = None  # travelled when the current coast began
    coast_realigning: bool = False  # the coast is pivoting back onto the tracked row
    coast_started_off: float = 0.0  # [rad] the heading error that pivot or stop began from
    commands: dict[Source, Command] = field(default_factory=dict)
    fallback_aligned: bool = False
    approach_state: str = "idle"
    approach_state_time: float = float("-inf")
    decision: Decision = Decision("idle", Source.NONE, "not started")
    # Multi-row missions: the turn, which row is driven, and where the last row ended.
    headland: HeadlandTurn | None = None
    rows_done: int = 0
    row_index: int = 0  # the row (lane of the mission) being driven, from 0
    row_start_travelled: float = 0.0  # travelled when this row's traverse began
    mission_failed: str = ""  # why the mission stopped short ("" while it has not)
    row_seen_until: float | None = None  # far end of the last trusted fit's borders [m]
    row_seen_travelled: float = 0.0  # travelled at that fit
    turn_times: list[tuple[float, float]] = field(default_factory=list)  # (begin, end) [s]
    turn_started: float | None = None
    row_widths: list[float] = field(default_factory=list)  # this row's two-sided fits [m]
    turn_reports: list[TurnReport] = field(default_factory=list)
    headland_held_since: float | None = None  # when the guard began holding a turn's move
    nmpc: NmpcWatch = field(default_factory=NmpcWatch)  # the NMPC's own state (nmpc/status)

    def __post_init__(self) -> None:
        self.headland = self.config.headland_turn()

    def note_row_status(self, status: RowStatus, now: float) -> None:
        self.status_streak = self.status_streak + 1 if status is self.row_status else 1
        self.row_status = status
        self.row_status_time = now

    def note_nmpc_state(self, state: NmpcState | None, now: float) -> None:
        """One NMPC answer's state (core.nmpc_status); None for a value not understood."""
        self.nmpc.note(state, now)

    def nmpc_state(self) -> NmpcState | None:
        """The NMPC's state, or None when unknown (none, or older than input_timeout)."""
        return self.nmpc.current(self.now, self.config.input_timeout)

    def nmpc_lane_lost(self) -> bool:
        """The NMPC's tracker has lost the lane, confirmed over recovery_confirm_frames of its
        answers (the same few frames that confirm a lost row before a recovery)."""
        return self.nmpc.lane_lost(self.now, self.config.input_timeout,
                                   self.config.recovery_confirm_frames)

    def note_row_heading(self, angle: float | None, evidence: float) -> None:
        """The row's middle line angle in the rover frame [rad] of a two-sided fit, fitted
        on `evidence` metres of row; None when the frame gave no trusted direction."""
        config = self.config
        trusted = (angle is not None and math.isfinite(angle)
                   and evidence >= config.recovery_row_evidence)
        predicted = self.tracked_row_angle()
        if trusted and predicted is not None:
            # A short fit that turns the row further than it can bend since the last trusted
            # one (the last plants of a ragged row end) vouches for nothing: the rover still
            # faces along the row it has been following (core.row_consistency).
            trusted = heading_consistent(self.consistency, predicted, angle,
                                         self.since_trusted_fit(), evidence)
        threshold = math.radians(config.recovery_heading_deg)
        misaligned = (trusted and threshold > 0.0 and abs(angle) > threshold
                      and self.travelled < config.recovery_heading_travel)
        self.misaligned_streak = self.misaligned_streak + 1 if misaligned else 0
        if trusted and not misaligned:
            self.heading_checked = True
        if trusted and self.row_status is not None and self.row_status.has_lane:
            # Not a near-perpendicular frame's one border across the view.
            self.trusted_heading, self.trusted_heading_travelled = angle, self.travelled
            self.trusted_heading_turned = self.turned
            self.trusted_heading_evidence = evidence

    def tracked_row_angle(self) -> float | None:
        """The row's direction in the rover frame now [rad, positive left]: the last
        trusted fit's, moved by the rover's turn since (odometry); None before any."""
        if self.trusted_heading is None:
            return None
        return wrap_angle(self.trusted_heading - (self.turned - self.trusted_heading_turned))

    def tracked_row_pivotable(self) -> bool:
        """Whether the coast may pivot onto the tracked row's direction (supervision.coast).

        A coast under way keeps the answer it began with, as facing_row does: past the hold
        distance the coast itself stops a rover that is off that direction, while handing
        it to the fallback mid-coast would align it with the view across the headland and
        start the coast over from there."""
        return pivotable(self.tracked_row_angle(), self.since_trusted_fit_at_coast_start(),
                         self.consistency)

    def since_trusted_fit(self) -> float:
        """Metres driven since the last trusted fit of the row's heading."""
        return self.travelled - self.trusted_heading_travelled

    def since_trusted_fit_at_coast_start(self) -> float:
        """since_trusted_fit as it was when the coast under way began (now without one)."""
        since = self.coast_start if self.coast_start is not None else self.travelled
        return since - self.trusted_heading_travelled

    def note_row_extent(self, extent: tuple[float, float] | None) -> None:
        """The stretch of row the last trusted fit rested on: where the row ends, ahead."""
        if extent is not None and self.row_status in (RowStatus.OK,
                                                      RowStatus.ONE_SIDE_MISSING):
            self.row_seen_until, self.row_seen_travelled = extent[1], self.travelled

    def note_borders(self, borders: Lane | None, extent: tuple[float, float] | None) -> None:
        """One row/borders message: the row width at the rover (how far to coast out of the
        row), the row's angle to the rover's heading (a misaligned start goes to the
        fallback), where the row ends (the headland turn's exit) and the lane the turn
        enters."""
        if borders is not None and self.row_status is RowStatus.OK:
            self.note_row_width(borders)
        evidence = extent[1] - extent[0] if extent is not None else 0.0
        self.note_row_heading(borders.middle.angle if borders is not None else None,
                              evidence)
        self.note_row_extent(extent)
        middle = borders.middle if borders is not None else None
        trusted = (middle is not None and evidence >= LANE_EVIDENCE
                   and self.row_status in (RowStatus.OK, RowStatus.ONE_SIDE_MISSING))
        self.note_lane(trusted, middle.angle if middle else None,
                       middle.intercept * math.cos(middle.angle) if middle else None)

    def note_lane(self, trusted: bool, heading: float | None, offset: float | None) -> None:
        """One fitted frame for the headland turn's entry (see LaneObservation)."""
        if self.headland is None or not self.headland.active:
            return
        ok = (trusted and heading is not None and offset is not None
              and math.isfinite(heading) and math.isfinite(offset))
        self.headland.observe(LaneObservation(ok, heading if ok else 0.0,
                                              offset if ok else 0.0))

    def note_motion(self, motion: Pose) -> None:
        """The rover's motion since the last forwarded command, for the turn's pose and the
        trusted row heading's prediction."""
        if math.isfinite(motion[2]):
            self.turned += motion[2]
        if self.headland is not None:
            self.headland.advance(motion)

    def note_forwarded(self, wanted: tuple[float, float], sent: tuple[float, float],
                       now: float) -> None:
        """What the turn asked for and what the guard let through: a turn held at a
        standstill for headland_blocked_timeout, its move zeroed by the collision guard or
        the sensor blind (a wall of foliage or nothing in view), fails with the reason, so
        it never waits for ever in the headland."""
        turn = self.headland
        moving = abs(wanted[0]) > HELD_SPEED or abs(wanted[1]) > HELD_SPEED
        guarded = (self.decision.source is Source.HEADLAND and moving
                   and abs(sent[0]) < HELD_SPEED and abs(sent[1]) < HELD_SPEED)
        blind = self.row_status is RowStatus.BLIND
        if not (turn.active and self.started and not self.emergency_stop
                and (guarded or blind)):
            self.headland_held_since = None
            return
        if self.headland_held_since is None:
            self.headland_held_since = now
        if now - self.headland_held_since >= self.config.headland_blocked_timeout:
            cause = "the sensor blind" if blind else "the collision guard (an obstacle)"
            turn.fail(f"{turn.phase.value} held by {cause} for "
                      f"{self.config.headland_blocked_timeout:g} s: stopped")
            self.headland_held_since = None
            # Failed here, not in the turn's branch: a blind hold ranks above it in the tree.
            if turn.report is not None:
                self.turn_reports.append(turn.report)
                self.mission_failed = turn.report.reason

    def row_end_ahead(self) -> float:
        """Where the row ends ahead of the rover [m] by the last trusted fit and the travel
        since; 0 (here) when no fit saw it."""
        if self.row_seen_until is None:
            return 0.0
        return self.row_seen_until - (self.travelled - self.row_seen_travelled)

    def row_end_left(self, coasted: float) -> float:
        """How far ahead the row still ends [m], `coasted` metres after the view was lost:
        where the last trusted fit saw it end, but never more than row_end_reach past a row
        width from the lost view. The row's last plants leave the view within about a row
        width of its end; a fit that also rests on the headland's hedge or fence reads the
        row as going on up to it, and must not send the rover across the headland."""
        bound = self.lane_width() + self.config.row_end_reach - coasted
        return min(self.row_end_ahead(), bound) if self.row_seen_until is not None else bound

    def rows_remaining(self) -> bool:
        return self.rows_done + 1 < self.config.rows_to_traverse

    def turn_side(self) -> TurnSide:
        """Serpentine: the first turn's side, then alternating."""
        first = TurnSide(self.config.first_turn)
        return first if self.row_index % 2 == 0 else first.other

    def begin_turn(self, coasted: float = 0.0) -> None:
        """The row is done and more remain: start the headland turn, `coasted` metres after
        the view was lost. The row end is row_end_left's, and never further than the blind
        coast still had to go."""
        self.rows_done += 1
        self.coast_start = None
        self.turn_started = self.now
        ahead = min(self.row_end_left(coasted), self.exit_distance() - coasted)
        self.headland.begin(self.turn_side(), self.lane_width(), ahead,
                            self.config.row_skip + 1)

    def lane_width(self) -> float:
        """The row's width for the crossing: the median of this row's two-sided fits, since
        the last few before the row end see only its thinning end plants and read narrow."""
        widths = self.row_widths[-MAX_ROW_WIDTHS:]
        if not widths:
            return self.row_width if self.row_width is not None else 1.5
        return float(sorted(widths)[len(widths) // 2])

    def finish_turn(self) -> None:
        """The NMPC takes over in the new lane: a new row's traverse begins."""
        self.row_index += 1
        self.row_start_travelled = self.travelled
        self.row_seen_until = None
        self.row_widths = []
        if self.headland.report is not None:
            self.turn_reports.append(self.headland.report)
        self.trusted_heading, self.trusted_heading_travelled = None, float("-inf")
        self.recovering = False
        self.status_streak = 0
        self.nmpc.reset()  # the last lane's lost state says nothing of this one
        if self.turn_started is not None:
            self.turn_times.append((self.turn_started, self.now))
        self.turn_started = None

    def row_travelled(self) -> float:
        """Metres travelled in the current row."""
        return self.travelled - self.row_start_travelled

    def headland_phase(self) -> HeadlandPhase:
        return self.headland.phase if self.headland is not None else HeadlandPhase.IN_ROW

    def progress(self) -> dict[str, object]:
        """The mission's progress: supervisor/progress and the diagnostics."""
        return {"row_index": self.row_index, "rows_done": self.rows_done,
                "rows_to_traverse": self.config.rows_to_traverse,
                "phase": self.headland_phase().value,
                "turn_side": self.turn_side().value,
                "mission_complete": self.mission_complete,
                "mission_failed": self.mission_failed}

    def facing_row(self) -> bool:
        """Whether the rover still faces along the row (see headland_heading_travel). The
        coast out of the row drives straight: a fit that vouched for the heading when it
        began still does, however far the coast has gone."""
        if self.fallback_aligned:
            return True
        config = self.config
        return (self.trusted_heading is not None
                and self.since_trusted_fit_at_coast_start() <= config.headland_heading_travel
                and abs(self.trusted_heading) <= math.radians(config.recovery_heading_deg))

    def awaiting_heading_check(self) -> bool:
        """At the start, before any frame's heading was checked (see recovery_heading_wait)."""
        config = self.config
        if (self.heading_checked or config.recovery_heading_deg <= 0.0
                or self.travelled >= config.recovery_heading_travel):
            return False
        if self.heading_wait_start is None:
            self.heading_wait_start = self.now
        return self.now - self.heading_wait_start < config.recovery_heading_wait

    def note_command(self, source: Source, linear: float, angular: float, now: float) -> None:
        self.commands[source] = Command(linear, angular, now)

    def note_row_width(self, borders) -> None:
        """Perpendicular distance between the inner borders (a Lane) at the rover."""
        slope = 0.5 * (borders.left.slope + borders.right.slope)
        width = (borders.left.intercept - borders.right.intercept) / math.hypot(1.0, slope)
        if 0.2 < width < 20.0:
            self.row_width = width
            self.row_widths.append(width)

    def exit_distance(self) -> float:
        """How far to coast blind out of the row: longer in wide rows (see the config).

        The width is this row's (lane_width), not the last fit's: the last fits before a
        wide row's end rest on its thinning end plants and read narrow, and a coast on them
        stops short of the row end."""
        config = self.config
        if self.row_width is None:
            return config.exit_distance
        return max(config.exit_distance, self.lane_width() + config.exit_beyond_width)

    def fresh_command(self, source: Source) -> Command | None:
        command = self.commands.get(source)
        if command is None or self.now - command.received > self.config.command_timeout:
            return None
        return command

    def row_is_stale(self) -> bool:
        return self.now - self.row_status_time > self.config.input_timeout

    def mission_running(self) -> bool:
        """Started, and neither complete, e-stopped nor failed: the commands flow."""
        return (self.started and not self.mission_complete and not self.emergency_stop
                and not self.mission_failed)

    def resumable(self) -> bool:
        """A multi-row mission stopped (or e-stopped) past its first row end, neither
        complete nor failed: a start carries on with it rather than take the headland or
        the new lane for the first row."""
        return (self.config.rows_to_traverse > 1 and not self.mission_complete
                and not self.mission_failed
                and (self.rows_done > 0 or self.headland_phase() is not HeadlandPhase.IN_ROW))

    def start(self) -> None:
        """An explicit start clears the latched emergency stop; it resumes an unfinished
        multi-row mission where it stopped (the turn's pose kept up by odometry meanwhile),
        and otherwise begins a new mission (after a completed or failed one)."""
        if self.resumable():
            self._resume()
            return
        self.started = True
        self.emergency_stop = False
        self.mission_complete = False
        self.recovering = False
        self.travelled = 0.0
        self.coast_start = None
        # travelled restarts at 0: a fit from the last mission must not look a metre old.
        self.trusted_heading, self.trusted_heading_travelled = None, float("-inf")
        self.heading_checked = False
        self.heading_wait_start = None
        self.rows_done, self.row_index, self.row_start_travelled = 0, 0, 0.0
        self.mission_failed = ""
        self.row_seen_until = None
        self.turn_times, self.turn_started = [], None
        self.row_widths, self.turn_reports = [], []
        self.headland_held_since = None
        self.nmpc.reset()
        self.headland.cancel()

    def _resume(self) -> None:
        """travelled restarts at 0 with the forwarder: every mark taken on it moves along."""
        shift = self.travelled
        self.started, self.emergency_stop = True, False
        self.travelled = 0.0
        self.row_start_travelled -= shift
        self.row_seen_travelled -= shift
        self.trusted_heading_travelled -= shift
        if self.coast_start is not None:
            self.coast_start -= shift
        self.recovering = False
        self.heading_checked = True  # mid-mission: the start check is the first row's
        self.headland_held_since = None

    def stop(self) -> None:
        self.started = False
