"""The headland turn: out of one lane, across the headland and into the next, with no GPS.

Nothing knows where the rover is in the vineyard. At the row end the turn frame is fixed
(origin at the rover, x along the row it leaves, y to the left) and the rover's pose in it
comes from the odometer (wheel odometry when fresh, else the commands sent). The geometry
comes from the row fitter: where the row ended (the last fit's seen extent) and how wide the
lane is (the last fitted row width). The manoeuvre is made of two primitives a skid-steer
base does well, pivots and straight drives:

  exiting   straight on until the pivot circle clears the row's end plants and posts
  turning   pivot 90 degrees toward the turn side
  crossing  straight across (row_skip + 1) lane pitches
  turning   pivot 90 degrees into the new lane
  entering  find the lane with the row fitter, square up to it and hand over to the NMPC

The next lane must show itself where it is expected: failing that, a bounded search (creep
toward the lane, small heading sweeps) and then a stop with the reason. Every command from
here goes through the supervisor's forwarder and collision guard like any other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from vineyard_nav.core.pose import Pose, clamp, compose, wrap_angle

HEADING_DONE = math.radians(1.0)  # a pivot ends within this of its target heading
DISTANCE_DONE = 0.01  # [m] a straight drive ends this close to its target
MIN_ANGULAR = 0.08  # [rad/s] pivots slow down near the target, but never below this
MIN_LINEAR = 0.06  # [m/s] straight drives slow down near the target, but never below this


class HeadlandPhase(StrEnum):
    IN_ROW = "in_row"
    EXITING = "exiting"
    TURNING = "turning"
    CROSSING = "crossing"
    ENTERING = "entering"
    FAILED = "failed"


class TurnSide(StrEnum):
    LEFT = "left"
    RIGHT = "right"

    @property
    def sign(self) -> float:
        return 1.0 if self is TurnSide.LEFT else -1.0

    @property
    def other(self) -> TurnSide:
        return TurnSide.RIGHT if self is TurnSide.LEFT else TurnSide.LEFT


@dataclass(frozen=True, slots=True)
class HeadlandGeometry:
    """What the turn needs to know, all in metres, all measured or configured, none mapped."""

    turn_radius: float  # the footprint's pivot circle (half its diagonal)
    margin: float  # clearance kept between that circle and the end plants
    depth_limit: float  # the rover's centre never goes further past the row end
    canopy_width: float  # one plant row's thickness: lane pitch = row width + this
    speed: float  # [m/s] straight drives
    angular_speed: float  # [rad/s] pivots
    gain: float = 1.5  # [1/s] heading hold and slow-down near a target


@dataclass(frozen=True, slots=True)
class EntryLimits:
    """When the next lane counts as found and the rover as aligned with it."""

    heading_tolerance: float  # [rad] hand over only within this of the row direction
    offset_tolerance: float  # [m] a larger lateral offset is stepped out first
    capture_heading: float  # [rad] a fit further off is not the lane expected
    capture_offset: float  # [m] nor is a lane centre further off the rover than this
    confirm_frames: int  # aligned frames in a row before the NMPC takes over
    settle_frames: int  # frames ignored after each motion (taken while moving)
    search_step: float  # [m] each creep toward the lane while searching
    search_distance: float  # [m] total creep before giving up
    search_sweep: float  # [rad] heading sweep either side at each search stop
    wait_frames: int  # frames without the lane before a search step


@dataclass(frozen=True, slots=True)
class LaneObservation:
    """One fitted frame in the rover frame: trusted means status ok or one_side_missing
    with both borders; heading is the row's middle-line angle, offset the lane centre's
    lateral position at the rover (positive to the left)."""

    trusted: bool
    heading: float = 0.0
    offset: float = 0.0


@dataclass(frozen=True, slots=True)
class HeadlandCommand:
    linear: float
    angular: float


@dataclass(frozen=True, slots=True)
class _Pivot:
    heading: float  # target heading in the turn frame


@dataclass(frozen=True, slots=True)
class _Drive:
    x: float  # target point in the turn frame
    y: float
    heading: float  # heading held on the way


@dataclass(slots=True)
class TurnReport:
    """What happened in one turn, for progress and metrics."""

    side: TurnSide
    row_end_ahead: float  # [m] where the row ended, ahead of the rover at the start
    cross_distance: float  # [m] planned crossing
    depth_used: float = 0.0  # [m] deepest the rover's centre went past the row end
    search_crept: float = 0.0  # [m]
    reason: str = ""


@dataclass
class HeadlandTurn:
    """The turn as a state machine, stepped with the rover's motion and fed fitted frames."""

    geometry: HeadlandGeometry
    entry: EntryLimits
    phase: HeadlandPhase = HeadlandPhase.IN_ROW
    pose: Pose = (0.0, 0.0, 0.0)
    report: TurnReport | None = None
    _moves: list[_Pivot | _Drive] = field(default_factory=list)
    _exit_x: float = 0.0
    _side: TurnSide = TurnSide.LEFT
    _settle: int = 0
    _aligned: int = 0
    _missing: int = 0
    _sweeps: list[float] = field(default_factory=list)
    _swept_here: bool = False
    _capture_offset: float = 0.0  # this turn's capture offset (see begin)

    @property
    def active(self) -> bool:
        return self.phase not in (HeadlandPhase.IN_ROW, HeadlandPhase.FAILED)

    def begin(self, side: TurnSide, row_width: float, row_end_ahead: float,
              lanes: int = 1) -> None:
        """Start a turn at the row end: the rover faces along the row it leaves, the row
        ended row_end_ahead metres ahead (negative: behind), and the next lane is `lanes`
        pitches of row_width + canopy_width toward `side`."""
        geometry = self.geometry
        self.pose = (0.0, 0.0, 0.0)
        self._side = side
        past = min(geometry.turn_radius + geometry.margin, geometry.depth_limit)
        self._exit_x = max(0.0, row_end_ahead + past)
        pitch = row_width + geometry.canopy_width
        cross = lanes * pitch
        # A lane centre half a pitch aside is as near the neighbouring lane as the one
        # expected: past that, the fit is the neighbour's, and squaring up to it would
        # enter the wrong lane (its offset is within any capture wider than a half pitch).
        self._capture_offset = min(self.entry.capture_offset, 0.5 * pitch)
        self.report = TurnReport(side, row_end_ahead, cross)
        lateral = side.sign * cross
        self._moves = [_Drive(self._exit_x, 0.0, 0.0), _Pivot(side.sign * math.pi / 2),
                       _Drive(self._exit_x, lateral, side.sign * math.pi / 2),
                       _Pivot(math.pi)]
        self._sweeps, self._swept_here = [], False
        self._aligned = self._missing = self._settle = 0
        self.phase = HeadlandPhase.EXITING
        self._note_depth()

    def fail(self, reason: str) -> None:
        """Give up the turn (the way stays blocked): stopped, with the reason."""
        if self.active:
            self.phase = HeadlandPhase.FAILED
            self._moves = []
            if self.report is not None:
                self.report.reason = reason

    def cancel(self) -> None:
        """Back in the row (an explicit start or stop): no turn is under way."""
        self.phase = HeadlandPhase.IN_ROW
        self._moves = []

    # Inputs -------------------------------------------------------------------------------
    def advance(self, motion: Pose) -> None:
        """The rover moved by `motion` (in its frame at the previous step)."""
        if self.active:
            self.pose = compose(self.pose, motion)
            self._note_depth()

    def observe(self, observation: LaneObservation) -> None:
        """One fitted frame; only frames taken at rest in the entering phase count."""
        if self.phase is not HeadlandPhase.ENTERING or self._moves:
            return
        if self._settle > 0:
            self._settle -= 1
            return
        entry = self.entry
        found = (observation.trusted and abs(observation.heading) <= entry.capture_heading
                 and abs(observation.offset) <= self._capture_offset)
        if not found:
            self._aligned = 0
            self._missing += 1
            if self._missing >= entry.wait_frames:
                self._missing = 0
                self._search()
            return
        self._missing = 0
        heading = self.pose[2]
        if abs(observation.heading) > entry.heading_tolerance:
            self._aligned = 0
            self._queue([_Pivot(heading + observation.heading)])
        elif abs(observation.offset) > entry.offset_tolerance:
            self._aligned = 0
            self._queue(self._side_step(observation.offset))
        else:
            self._aligned += 1
            if self._aligned >= entry.confirm_frames:
                self.phase = HeadlandPhase.IN_ROW
                self.report.reason = "lane found and aligned"

    # Output -------------------------------------------------------------------------------
    def command(self) -> HeadlandCommand:
        """The command for this step (zero while looking at the lane or after a failure)."""
        while self.active and self._moves:
            command = self._move_command(self._moves[0])
            if command is not None:
                return command
            self._moves.pop(0)
            self._settle = self.entry.settle_frames
            self._update_phase()
        return HeadlandCommand(0.0, 0.0)

    # Internals ----------------------------------------------------------------------------
    def _move_command(self, move: _Pivot | _Drive) -> HeadlandCommand | None:
        """The command toward one primitive, or None once it is done."""
        geometry = self.geometry
        x, y, theta = self.pose
        if isinstance(move, _Pivot):
            error = wrap_angle(move.heading - theta)
            if abs(error) <= HEADING_DONE:
                return None
            speed = clamp(geometry.gain * abs(error), MIN_ANGULAR, geometry.angular_speed)
            return HeadlandCommand(0.0, math.copysign(speed, error))
        direction = (math.cos(move.heading), math.sin(move.heading))
        remaining = (move.x - x) * direction[0] + (move.y - y) * direction[1]
        if remaining <= DISTANCE_DONE:
            return None
        # Hold the heading and pull back onto the straight line through the target.
        cross = -(move.x - x) * direction[1] + (move.y - y) * direction[0]
        correction = clamp(cross, -0.3, 0.3)
        error = wrap_angle(move.heading + correction - theta)
        linear = clamp(geometry.gain * remaining, MIN_LINEAR, geometry.speed)
        angular = clamp(geometry.gain * error, -geometry.angular_speed, geometry.angular_speed)
        return HeadlandCommand(linear, angular)

    def _update_phase(self) -> None:
        if self.phase is HeadlandPhase.ENTERING:
            return
        left = len(self._moves)
        self.phase = {3: HeadlandPhase.TURNING, 2: HeadlandPhase.CROSSING,
                      1: HeadlandPhase.TURNING}.get(left, HeadlandPhase.ENTERING)

    def _queue(self, moves: list[_Pivot | _Drive]) -> None:
        self._moves = list(moves)

    def _forward_point(self, distance: float, heading: float) -> tuple[float, float]:
        x, y, _ = self.pose
        return x + distance * math.cos(heading), y + distance * math.sin(heading)

    def _side_step(self, offset: float) -> list[_Pivot | _Drive]:
        """Pivot toward the lane centre, drive the offset, pivot back."""
        heading = self.pose[2]
        toward = heading + math.copysign(math.pi / 2, offset)
        x, y = self._forward_point(abs(offset), toward)
        return [_Pivot(toward), _Drive(x, y, toward), _Pivot(heading)]

    def _search(self) -> None:
        """Sweep the heading at this stop, then creep on; fail past search_distance."""
        entry, report = self.entry, self.report
        lane_heading = math.pi  # the new lane runs back along the turn frame's -x
        if not self._swept_here and entry.search_sweep > 0.0:
            if not self._sweeps:
                self._sweeps = [entry.search_sweep, -entry.search_sweep, 0.0]
            self._queue([_Pivot(lane_heading + self._sweeps.pop(0))])
            self._swept_here = not self._sweeps
            return
        if report.search_crept + entry.search_step > entry.search_distance + 1e-9:
            self.phase = HeadlandPhase.FAILED
            report.reason = (f"next lane not found after {report.search_crept:.1f} m of "
                             f"search and sweeps of {math.degrees(entry.search_sweep):.0f} "
                             "deg: stopped")
            self._moves = []
            return
        self._swept_here = False
        report.search_crept += entry.search_step
        x, y = self._forward_point(entry.search_step, lane_heading)
        self._queue([_Pivot(lane_heading), _Drive(x, y, lane_heading)])

    def _note_depth(self) -> None:
        if self.report is not None:
            depth = self.pose[0] - self.report.row_end_ahead
            self.report.depth_used = max(self.report.depth_used, depth)
