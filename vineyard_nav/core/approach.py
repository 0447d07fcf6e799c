"""Target approach: drive beside a detected target object, hold there, then hand back.

The paper's multi-task navigation triggers a "Target approach" process that "smoothly guides
the robot to a desired position near the target". With no localisation, everything lives in the
current rover frame (base_link): the target track, the stop pose and the memory of visited
targets are moved by dead reckoning of the rover's own commands at every update, and corrected
by detections while the camera still sees the target. The D455 loses a target beside the lane
about 1.5 m before the stop (87 degree field of view), so the last stretch is driven blind.

States: idle -> approaching -> holding -> done -> idle (ready for the next target).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields
from enum import StrEnum

from vineyard_nav.core.geometry import Lane
from vineyard_nav.core.targets import TargetDetection


class ApproachState(StrEnum):
    """The states the supervisor sees on approach/state."""

    IDLE = "idle"
    APPROACHING = "approaching"
    HOLDING = "holding"
    DONE = "done"


class StopSide(StrEnum):
    """Which side of the target the rover stops on; AUTO keeps the rover in its lane."""

    AUTO = "auto"
    LEFT = "left"
    RIGHT = "right"


@dataclass(frozen=True, slots=True)
class TargetApproachConfig:
    """Stop pose, controller, tracking and memory parameters (metres, seconds, radians/s).

    Defaults suit a Clearpath Jackal (0.508 x 0.430 m) and 0.5 x 0.35 x 0.3 m fruit boxes seen
    by a D455 mounted 0.25 m ahead of base_link.
    """

    # Stop pose: rover centre beside the target centre, heading along the row.
    stand_off: float = 0.7
    along_offset: float = 0.0
    stop_side: str = "auto"
    rover_length: float = 0.508
    rover_width: float = 0.430
    safety_margin: float = 0.2
    # Speed profile and limits.
    maximum_linear_speed: float = 0.4
    maximum_angular_speed: float = 1.0
    acceleration: float = 0.5
    deceleration: float = 0.4
    final_approach_gain: float = 1.0
    creep_speed: float = 0.04
    position_tolerance: float = 0.02
    # Steering law, per metre travelled: critically damped when heading_gain^2 = 4 lateral_gain.
    lateral_gain: float = 4.0
    heading_gain: float = 4.0
    maximum_lateral_error: float = 0.5
    maximum_curvature: float = 2.0
    # Which detections start an approach.
    trigger_distance: float = 4.0
    minimum_target_x: float = 1.5
    maximum_target_lateral: float = 2.5
    minimum_confidence: float = 0.3
    confirmations: int = 2
    association_gate: float = 0.5
    # Tracking: the camera's view, detection noise and dead-reckoning drift.
    camera_x: float = 0.25
    view_half_angle_deg: float = 38.5
    minimum_view_range: float = 0.4
    maximum_view_range: float = 6.0
    detection_noise: float = 0.01
    dead_reckoning_noise: float = 0.05
    actuator_time_constant: float = 0.1
    lost_timeout: float = 1.0
    maximum_blind_distance: float = 3.0
    lane_heading_gain: float = 0.2
    # Holding and the memory of visited targets.
    dwell_time: float = 3.0
    visited_radius: float = 1.0
    visited_forget_distance: float = 10.0

    def validate(self) -> None:
        """Raise ValueError naming the first bad field, so a typo in YAML fails at start-up."""
        for item in fields(self):
            value = getattr(self, item.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"{item.name} must be finite, got {value}")
        for name in ("stand_off", "rover_length", "rover_width", "maximum_linear_speed",
                     "maximum_angular_speed", "acceleration", "deceleration",
                     "final_approach_gain", "position_tolerance", "lateral_gain", "heading_gain",
                     "maximum_lateral_error", "maximum_curvature", "trigger_distance",
                     "maximum_target_lateral", "association_gate", "maximum_view_range",
                     "detection_noise", "lost_timeout", "maximum_blind_distance",
                     "visited_radius", "visited_forget_distance"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("safety_margin", "creep_speed", "minimum_view_range", "dead_reckoning_noise",
                     "actuator_time_constant", "dwell_time"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.stop_side not in tuple(StopSide):
            raise ValueError(f"stop_side must be one of {[s.value for s in StopSide]}, "
                             f"got '{self.stop_side}'")
        if self.stand_off <= 0.5 * self.rover_width + self.safety_margin:
            raise ValueError("stand_off must exceed half the rover_width plus the safety_margin")
        if self.creep_speed > self.maximum_linear_speed:
            raise ValueError("creep_speed must not exceed maximum_linear_speed")
        if self.lateral_gain * self.maximum_lateral_error >= self.heading_gain:
            # Otherwise no approach heading balances the lateral term and the rover circles.
            raise ValueError("lateral_gain * maximum_lateral_error must be below heading_gain")
        if not 0.0 < self.view_half_angle_deg < 90.0:
            raise ValueError(f"view_half_angle_deg must be within (0, 90), got "
                             f"{self.view_half_angle_deg}")
        if self.maximum_view_range <= self.minimum_view_range:
            raise ValueError("maximum_view_range must exceed minimum_view_range")
        if not 0.0 <= self.minimum_confidence <= 1.0:
            raise ValueError(f"minimum_confidence must be within [0, 1], got "
                             f"{self.minimum_confidence}")
        if not 0.0 <= self.lane_heading_gain <= 1.0:
            raise ValueError(f"lane_heading_gain must be within [0, 1], got "
                             f"{self.lane_heading_gain}")
        if self.confirmations < 1:
            raise ValueError(f"confirmations must be >= 1, got {self.confirmations}")
        if self.minimum_target_x >= self.trigger_distance:
            raise ValueError("minimum_target_x must be below trigger_distance")


@dataclass(frozen=True, slots=True)
class ApproachOutput:
    """One update's result; goal and distance are None while idle.

    event names what happened on this update ("" when nothing did): started, reached,
    dwell_complete, lost, blind_too_long, too_close, cancelled.
    """

    state: ApproachState
    command: tuple[float, float]
    goal: tuple[float, float] | None
    distance_to_goal: float | None
    target_id: int | None
    goal_heading: float | None = None
    event: str = ""

    @property
    def active(self) -> bool:
        """True while the approach, not the row follower, should drive the rover."""
        return self.state in (ApproachState.APPROACHING, ApproachState.HOLDING)


@dataclass(slots=True)
class _Track:
    """The target being approached, in the current rover frame."""

    x: float
    y: float
    width: float
    length: float
    variance: float
    last_seen: float
    row_heading: float
    side: float
    blind_distance: float = 0.0


@dataclass(slots=True)
class _Candidate:
    """A detection waiting for confirmation before an approach starts."""

    x: float
    y: float
    count: int
    last_seen: float


_STOPPED = (0.0, 0.0)
# twist_mux on Clearpath rovers drops a command 0.5 s after it was sent.
_MAXIMUM_STEP = 0.5


class TargetApproach:
    """The target approach state machine and its goal-pose controller."""

    def __init__(self, config: TargetApproachConfig | None = None) -> None:
        self.config = config or TargetApproachConfig()
        self.config.validate()
        self.reset()

    # ------------------------------------------------------------------ public
    def reset(self) -> None:
        """Forget everything, the visited targets included."""
        self.state = ApproachState.IDLE
        # Visited targets as [x, y, distance driven since the visit], in the rover frame.
        self._visited: list[list[float]] = []
        self._track: _Track | None = None
        self._candidate: _Candidate | None = None
        self._target_id = 0
        self._hold_start = 0.0
        self._last_command = _STOPPED
        self._velocity = _STOPPED
        self._last_now: float | None = None

    @property
    def visited(self) -> tuple[tuple[float, float], ...]:
        """Where the targets already served are now, in the current rover frame."""
        return tuple((x, y) for x, y, _ in self._visited)

    def cancel(self) -> ApproachOutput:
        """Abandon the current approach (e.g. the mission changed); the target is not visited."""
        self._abort()
        return self._output(_STOPPED, "cancelled")

    def update(
        self,
        now: float,
        detections: Iterable[TargetDetection],
        applied_command: Sequence[float] = _STOPPED,
        dt: float | None = None,
        lane: Lane | None = None,
    ) -> ApproachOutput:
        """Advance by one control period.

        applied_command is the (v, omega) the rover executed since the previous update (the last
        published command when nothing better is known) and dt how long it did; dt defaults to
        the time since the previous update. detections are those of the camera frames that
        arrived since the previous update: an empty list is normal between frames, and passing
        a frame twice would count it twice. lane, when the row detector has one, aligns the
        stop heading with the row.
        """
        now = self._sanitised_time(now)
        elapsed = self._elapsed(now, dt)
        self._dead_reckon(applied_command, elapsed)
        if lane is not None and lane.is_finite() and self._track is not None:
            self._align_with_lane(lane)
        usable = [d for d in detections if _usable(d, self.config.minimum_confidence)]
        if self.state is ApproachState.DONE:
            self.state = ApproachState.IDLE
        if self.state is ApproachState.IDLE:
            return self._update_idle(now, usable, applied_command, lane)
        if self.state is ApproachState.APPROACHING:
            return self._update_approaching(now, usable, elapsed)
        return self._update_holding(now)

    # ------------------------------------------------------------ state steps
    def _update_idle(self, now: float, detections: list[TargetDetection],
                     applied_command: Sequence[float], lane: Lane | None) -> ApproachOutput:
        candidate = self._candidate
        if candidate is not None and now - candidate.last_seen > self.config.lost_timeout:
            candidate = self._candidate = None
        eligible = [d for d in detections if self._eligible(d)]
        if not eligible:
            return self._output(_STOPPED)
        nearest = min(eligible, key=lambda d: math.hypot(d.position[0], d.position[1]))
        x, y = nearest.position[0], nearest.position[1]
        if candidate is not None and math.hypot(x - candidate.x, y - candidate.y) \
                <= self.config.association_gate:
            candidate.x, candidate.y, candidate.count = x, y, candidate.count + 1
            candidate.last_seen = now
        else:
            candidate = self._candidate = _Candidate(x, y, 1, now)
        if candidate.count < self.config.confirmations:
            return self._output(_STOPPED)
        self._start(now, nearest, applied_command, lane)
        return self._update_approaching(now, [], 0.0, event="started")

    def _update_approaching(self, now: float, detections: list[TargetDetection],
                            elapsed: float, event: str = "") -> ApproachOutput:
        track = self._track
        assert track is not None
        matched = self._associate(detections)
        if matched is not None:
            track.last_seen = now
            if self._fully_visible(track):
                self._refine(matched)
        abort = self._abort_reason(now)
        if abort:
            if abort == "too_close":
                self._remember(track.x, track.y)
            self._abort()
            return self._output(_STOPPED, abort)
        goal_x, goal_y, heading = self._goal()
        along, lateral, heading_error = _goal_errors(goal_x, goal_y, heading)
        # Stop commanding when what is left is what the rover will still coast.
        coasting = max(self._velocity[0], 0.0) * self.config.actuator_time_constant
        if along <= self.config.position_tolerance + coasting:
            self.state = ApproachState.HOLDING
            self._hold_start = now
            return self._output(_STOPPED, event or "reached")
        command = self._command(along, lateral, heading_error, elapsed)
        return self._output(command, event)

    def _update_holding(self, now: float) -> ApproachOutput:
        self._hold_start = min(self._hold_start, now)  # a clock that jumped back (sim reset)
        if now - self._hold_start < self.config.dwell_time:
            return self._output(_STOPPED)
        track = self._track
        assert track is not None
        self._remember(track.x, track.y)
        self.state = ApproachState.DONE
        output = self._output(_STOPPED, "dwell_complete")
        self._track = None
        return output

    # ----------------------------------------------------------- transitions
    def _start(self, now: float, detection: TargetDetection, applied_command: Sequence[float],
               lane: Lane | None) -> None:
        x, y = detection.position[0], detection.position[1]
        row_heading = lane.middle.angle if lane is not None and lane.is_finite() else 0.0
        self._track = _Track(
            x=x, y=y,
            width=_plausible_extent(detection.size[1]),
            length=_plausible_extent(detection.size[0]),
            variance=self._detection_variance(x, y),
            last_seen=now,
            row_heading=row_heading,
            side=self._stop_side(x, y, lane),
        )
        self._candidate = None
        self._target_id += 1
        self.state = ApproachState.APPROACHING
        linear, _ = _command_pair(applied_command)
        self._last_command = (_clip(linear, 0.0, self.config.maximum_linear_speed), 0.0)

    def _abort(self) -> None:
        self.state = ApproachState.IDLE
        self._track = None
        self._candidate = None
        self._last_command = _STOPPED

    def _abort_reason(self, now: float) -> str:
        """Why the approach cannot go on, or "" when it can."""
        track = self._track
        assert track is not None
        config = self.config
        # Only while the whole box is in view: a clipped box may legitimately go undetected.
        if self._fully_visible(track) and now - track.last_seen > config.lost_timeout:
            return "lost"
        if track.blind_distance > config.maximum_blind_distance:
            return "blind_too_long"
        if self._clearance(track) < 0.5 * config.safety_margin:
            # The plan keeps the full margin; half of it left means the estimate went wrong.
            return "too_close"
        return ""

    def _remember(self, x: float, y: float) -> None:
        self._visited.append([x, y, 0.0])

    # -------------------------------------------------------------- selection
    def _eligible(self, detection: TargetDetection) -> bool:
        """Ahead, within reach, beside the lane, and not a target already served."""
        config = self.config
        x, y = detection.position[0], detection.position[1]
        if x < config.minimum_target_x or math.hypot(x, y) > config.trigger_distance:
            return False
        if abs(y) > config.maximum_target_lateral:
            return False
        return all(math.hypot(x - vx, y - vy) > config.visited_radius
                   for vx, vy, _ in self._visited)

    def _stop_side(self, x: float, y: float, lane: Lane | None) -> float:
        """+1 to stop on the target's left (larger y), -1 on its right."""
        side = self.config.stop_side
        if side == StopSide.LEFT:
            return 1.0
        if side == StopSide.RIGHT:
            return -1.0
        offset = lane.middle.signed_distance(x, y) if lane is not None and lane.is_finite() else y
        return -1.0 if offset > 0.0 else 1.0

    # --------------------------------------------------------------- tracking
    def _associate(self, detections: list[TargetDetection]) -> TargetDetection | None:
        track = self._track
        assert track is not None
        best, best_distance = None, self.config.association_gate
        for detection in detections:
            distance = math.hypot(detection.position[0] - track.x, detection.position[1] - track.y)
            if distance <= best_distance:
                best, best_distance = detection, distance
        return best

    def _refine(self, detection: TargetDetection) -> None:
        """Scalar Kalman update: near detections (noise ~ range^2) outweigh the far first one."""
        track = self._track
        assert track is not None
        x, y = detection.position[0], detection.position[1]
        measurement_variance = self._detection_variance(x, y)
        gain = track.variance / (track.variance + measurement_variance)
        track.x += gain * (x - track.x)
        track.y += gain * (y - track.y)
        track.variance *= 1.0 - gain
        track.width += gain * (_plausible_extent(detection.size[1]) - track.width)
        track.length += gain * (_plausible_extent(detection.size[0]) - track.length)
        track.blind_distance = 0.0

    def _detection_variance(self, x: float, y: float) -> float:
        distance = max(1.0, math.hypot(x - self.config.camera_x, y))
        return (self.config.detection_noise * distance**2) ** 2

    def _view_angles(self, x: float, y: float) -> tuple[float, float]:
        """Range and bearing of a point seen from the camera."""
        forward = x - self.config.camera_x
        return math.hypot(forward, y), abs(math.atan2(y, forward))

    def _in_view(self, x: float, y: float) -> bool:
        config = self.config
        distance, bearing = self._view_angles(x, y)
        return (config.minimum_view_range <= distance <= config.maximum_view_range
                and bearing <= math.radians(config.view_half_angle_deg))

    def _fully_visible(self, track: _Track) -> bool:
        """Every footprint corner is in view: a clipped box would bias the measured centre."""
        half_length, half_width = 0.5 * track.length, 0.5 * track.width
        return all(self._in_view(track.x + sx * half_length, track.y + sy * half_width)
                   for sx in (-1.0, 1.0) for sy in (-1.0, 1.0))

    def _align_with_lane(self, lane: Lane) -> None:
        """The row lines stay in view when the target does not: a drift-free heading cue."""
        track = self._track
        assert track is not None
        error = _wrapped(lane.middle.angle - track.row_heading)
        track.row_heading += self.config.lane_heading_gain * error

    # ------------------------------------------------------------ dead reckoning
    def _dead_reckon(self, applied_command: Sequence[float], elapsed: float) -> None:
        """Move everything remembered into the new rover frame.

        The applied command is passed through a first-order actuator model: a rover that is
        told to stop keeps rolling for about one time constant, and ignoring that is a few
        centimetres of error over the blind stretch.
        """
        linear, angular = _command_pair(applied_command)
        time_constant = self.config.actuator_time_constant
        blend = 1.0 if time_constant <= 0.0 else 1.0 - math.exp(-elapsed / time_constant)
        previous = self._velocity
        self._velocity = (previous[0] + blend * (linear - previous[0]),
                          previous[1] + blend * (angular - previous[1]))
        if elapsed <= 0.0:
            return
        dx, dy, dtheta = _arc_motion(self._velocity[0], self._velocity[1], elapsed)
        distance = math.hypot(dx, dy)
        track = self._track
        if track is not None:
            track.x, track.y = _into_new_frame(track.x, track.y, dx, dy, dtheta)
            track.row_heading = _wrapped(track.row_heading - dtheta)
            track.variance += self.config.dead_reckoning_noise**2 * distance
            if not self._fully_visible(track):
                track.blind_distance += distance
        if self._candidate is not None:
            candidate = self._candidate
            candidate.x, candidate.y = _into_new_frame(candidate.x, candidate.y, dx, dy, dtheta)
        for visited in self._visited:
            visited[0], visited[1] = _into_new_frame(visited[0], visited[1], dx, dy, dtheta)
            visited[2] += distance
        self._visited = [v for v in self._visited
                        if v[2] <= self.config.visited_forget_distance]

    # -------------------------------------------------------------- controller
    def _goal(self) -> tuple[float, float, float]:
        """Stop pose beside the target: along the row by along_offset, across it by the
        stand-off, widened if this target is wider than the margin allows."""
        track = self._track
        assert track is not None
        config = self.config
        stand_off = max(config.stand_off,
                        0.5 * config.rover_width + 0.5 * track.width + config.safety_margin)
        heading = track.row_heading
        cosine, sine = math.cos(heading), math.sin(heading)
        lateral = track.side * stand_off
        return (track.x + cosine * config.along_offset - sine * lateral,
                track.y + sine * config.along_offset + cosine * lateral,
                heading)

    def _command(self, along: float, lateral: float, heading_error: float,
                 elapsed: float) -> tuple[float, float]:
        """Speed from the stop profile, turn rate from a Lyapunov path law on the goal line.

        With V = k_y e^2 / 2 + (1 - cos(psi)), the curvature kappa = -k_y e - k_psi sin(psi)
        gives dV/ds = -k_psi sin(psi)^2 <= 0 per metre travelled, so the lateral convergence
        does not depend on the speed and slowing down at the stop cannot make it oscillate.
        """
        config = self.config
        linear = self._profile_speed(along, elapsed)
        error = _clip(lateral, -config.maximum_lateral_error, config.maximum_lateral_error)
        curvature = -config.lateral_gain * error - config.heading_gain * math.sin(heading_error)
        curvature = _clip(curvature, -config.maximum_curvature, config.maximum_curvature)
        angular = linear * curvature
        if abs(angular) > config.maximum_angular_speed:
            # Keep the path, not the speed: slow down until the turn rate fits.
            linear = config.maximum_angular_speed / abs(curvature)
            angular = math.copysign(config.maximum_angular_speed, angular)
        command = _finite_command(linear, angular, config)
        self._last_command = command
        return command

    def _profile_speed(self, along: float, elapsed: float) -> float:
        """Limited acceleration, braking at `deceleration`, linear in distance at the end.

        The square-root braking curve alone has infinite gain at the stop; the final linear
        part (gain ~1/s) stays overdamped with an actuator lag up to a quarter second.
        """
        config = self.config
        remaining = max(0.0, along - config.position_tolerance)
        speed = min(config.maximum_linear_speed,
                    math.sqrt(2.0 * config.deceleration * remaining),
                    config.final_approach_gain * along)
        speed = max(speed, config.creep_speed)
        previous = self._last_command[0]
        step = max(elapsed, 0.0)
        # Twice the profile's braking: the profile itself is met, a jump of the goal is not.
        return _clip(speed, previous - 2.0 * config.deceleration * step,
                     previous + config.acceleration * step)

    def _clearance(self, track: _Track) -> float:
        """Gap between the rover footprint and the target's box (both axis-aligned here)."""
        config = self.config
        gap_x = abs(track.x) - 0.5 * (config.rover_length + track.length)
        gap_y = abs(track.y) - 0.5 * (config.rover_width + track.width)
        return math.hypot(max(gap_x, 0.0), max(gap_y, 0.0)) if max(gap_x, gap_y) > 0 else 0.0

    # ----------------------------------------------------------------- output
    def _output(self, command: tuple[float, float], event: str = "") -> ApproachOutput:
        if self._track is None or self.state is ApproachState.IDLE:
            # An abort still says which target it gave up on.
            target_id = self._target_id if event else None
            return ApproachOutput(self.state, command, None, None, target_id, None, event)
        goal_x, goal_y, heading = self._goal()
        return ApproachOutput(self.state, command, (goal_x, goal_y), math.hypot(goal_x, goal_y),
                              self._target_id, heading, event)

    def _sanitised_time(self, now: float) -> float:
        value = _finite_or_none(now)
        if value is None:
            return self._last_now if self._last_now is not None else 0.0
        return value

    def _elapsed(self, now: float, dt: float | None) -> float:
        """The period to integrate: dt if usable, else the time since the last update.

        Capped at twist_mux's 0.5 s timeout: a rover left without commands stops by then, so a
        stalled loop must not dead-reckon it across the field.
        """
        previous, self._last_now = self._last_now, now
        if dt is not None:
            elapsed = _finite_or_none(dt) or 0.0
        else:
            elapsed = now - previous if previous is not None else 0.0
        return _clip(elapsed, 0.0, _MAXIMUM_STEP)


# -------------------------------------------------------------------- helpers
def _usable(detection: TargetDetection, minimum_confidence: float) -> bool:
    """Finite and confident enough; anything malformed is dropped, never raised on."""
    try:
        finite = detection.is_finite()
    except (AttributeError, TypeError, ValueError):
        return False
    return finite and detection.confidence >= minimum_confidence


def _plausible_extent(extent: float) -> float:
    """A detected box size, bounded so one odd detection cannot push the stop pose away."""
    return _clip(extent, 0.1, 1.0)


def _goal_errors(goal_x: float, goal_y: float, heading: float) -> tuple[float, float, float]:
    """Distance left along the goal line, the rover's offset from it (+ left) and its
    heading relative to it."""
    cosine, sine = math.cos(heading), math.sin(heading)
    along = goal_x * cosine + goal_y * sine
    lateral = goal_x * sine - goal_y * cosine
    return along, lateral, _wrapped(-heading)


def _arc_motion(linear: float, angular: float, duration: float) -> tuple[float, float, float]:
    """Exact unicycle displacement under a constant command (no special case at omega = 0)."""
    turn = angular * duration
    half = 0.5 * turn
    sinc = math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0
    chord = linear * duration * sinc
    return chord * math.cos(half), chord * math.sin(half), turn


def _into_new_frame(x: float, y: float, dx: float, dy: float, dtheta: float
                    ) -> tuple[float, float]:
    cosine, sine = math.cos(dtheta), math.sin(dtheta)
    shifted_x, shifted_y = x - dx, y - dy
    return cosine * shifted_x + sine * shifted_y, -sine * shifted_x + cosine * shifted_y


def _wrapped(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _clip(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


def _command_pair(command: Sequence[float] | None) -> tuple[float, float]:
    """(v, omega) from whatever the caller had, zeros where it was missing or not finite."""
    try:
        values = [float(value) for value in command][:2]  # type: ignore[union-attr]
    except (TypeError, ValueError):
        values = []
    values += [0.0] * (2 - len(values))
    return _finite_or_zero(values[0]), _finite_or_zero(values[1])


def _finite_or_none(value: float | None) -> float | None:
    try:
        value = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _finite_or_zero(value: float) -> float:
    finite = _finite_or_none(value)
    return 0.0 if finite is None else finite


def _finite_command(linear: float, angular: float, config: TargetApproachConfig
                    ) -> tuple[float, float]:
    """The last line of defence: finite and inside (v_max, omega_max), forward only."""
    linear = _clip(_finite_or_zero(linear), 0.0, config.maximum_linear_speed)
    angular = _clip(_finite_or_zero(angular), -config.maximum_angular_speed,
                    config.maximum_angular_speed)
    return linear, angular
