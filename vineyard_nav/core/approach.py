"""Target approach: drive beside a detected target object, hold there, then hand back.

The paper's multi-task navigation triggers a "Target approach" process that "smoothly guides
the robot to a desired position near the target". With no localisation, everything lives in the
current rover frame (base_link): the target track, the stop pose and the memory of visited
targets are moved by dead reckoning of the rover's own commands at every update, and corrected
by detections while the camera still sees the target. The D455 loses a target beside the lane
about 1.5 m before the stop (87 degree field of view), so the last stretch is driven blind.

A fruit box sits at the foot of the vines: with the nominal stand-off, the stop pose beside it
is a few centimetres from the other row's canopy. Two things keep the rover off the plants. The
stop pose is chosen in the row corridor (the row borders the row detector sees): the nominal
stand-off when it keeps the safety margin to both the target and the far border, else the
nearest stand-off that does, else (a lane too narrow for both margins) the pose with equal gaps
to the target and the border. And with a lane planner (the row follower's NMPC) the rover is
driven there by the planner, on a lane that joins the stop pose's line ahead, under the row's
keep-in and obstacle constraints, with the speed capped by the stop profile; without one (or
without a recent row view) the goal-line law below drives.

States: idle -> approaching -> holding -> done -> idle (ready for the next target).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.core.lane_tracking import lane_in_frame
from vineyard_nav.core.nmpc_config import VelocityLimits
from vineyard_nav.core.pose import (
    ORIGIN_POSE,
    clamp,
    integrate_pose,
    point_to_frame,
    to_frame,
    wrap_angle,
)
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


class StopPose(StrEnum):
    """How the stand-off of the stop pose was chosen in the row corridor."""

    NOMINAL = "nominal"  # the configured stand-off keeps both margins
    CLAMPED = "clamped"  # moved to the nearest stand-off that keeps both margins
    # The lane is too narrow for both margins: equal gaps to the target and the far border.
    INFEASIBLE = "infeasible"


@dataclass(frozen=True, slots=True)
class RowCorridor:
    """What the row detector saw of the row, in the current rover frame.

    borders are the raw row borders (not shifted by the safety margin) and obstacles the (M, 2)
    points inside the row that are not a border: canopy leaning in, posts, the target itself.
    """

    borders: Lane | None
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


class LanePlanner(Protocol):
    """The row follower's optimiser as the approach drives it; NmpcController fits."""

    def step(self, lane: Lane, row_borders: Lane | None = None,
             obstacles: np.ndarray | None = None,
             previous_command: tuple[float, float] | None = None,
             elapsed: float | None = None, limits: VelocityLimits | None = None) -> Any:
        """One plan in the current rover frame; the answer has a (v, omega) `command`."""

    def reset(self) -> None:
        """Forget the warm start (another controller drove in between)."""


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
    # At most blind_speed from blind_settle_distance before the target leaves the view, and
    # the dead time from a command to the wheels (supervisor, twist_mux, drive).
    blind_speed: float = 0.2
    blind_settle_distance: float = 0.6
    command_delay: float = 0.1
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
    # The row corridor: the lane the planner centres on (its half width, and how far ahead
    # it joins the stop pose's line), how long a row view is trusted, how much each new view
    # moves the stand-off, the gap to the target below which no lane squeezes the stop pose,
    # how long the planner may hold the rover still before the approach gives up on a blocked
    # target, the period of the planner's steps (its own time step), and how far ahead an
    # obstacle point in the rover's path is remembered once out of view.
    goal_lane_half_width: float = 0.2
    pursuit_distance: float = 1.5
    corridor_timeout: float = 0.5
    stand_off_gain: float = 0.3
    minimum_target_gap: float = 0.1
    blocked_timeout: float = 3.0
    planner_period: float = 0.1
    obstacle_memory_distance: float = 2.0

    def validate(self) -> None:
        """Raise ValueError naming the first bad field, so a typo in YAML fails at start-up."""
        for item in fields(self):
            value = getattr(self, item.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"{item.name} must be finite, got {value}")
        for name in ("stand_off", "rover_length", "rover_width", "maximum_linear_speed",
                     "maximum_angular_speed", "acceleration", "deceleration",
                     "final_approach_gain", "blind_speed", "position_tolerance", "lateral_gain",
                     "heading_gain", "maximum_lateral_error", "maximum_curvature",
                     "trigger_distance", "maximum_target_lateral", "association_gate",
                     "maximum_view_range", "detection_noise", "lost_timeout",
                     "maximum_blind_distance", "visited_radius", "visited_forget_distance",
                     "goal_lane_half_width", "pursuit_distance", "corridor_timeout",
                     "blocked_timeout", "planner_period", "obstacle_memory_distance"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("safety_margin", "creep_speed", "blind_settle_distance", "command_delay",
                     "minimum_view_range", "dead_reckoning_noise", "actuator_time_constant",
                     "dwell_time", "minimum_target_gap"):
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
        if not 0.0 < self.stand_off_gain <= 1.0:
            raise ValueError(f"stand_off_gain must be within (0, 1], got {self.stand_off_gain}")
        if self.confirmations < 1:
            raise ValueError(f"confirmations must be >= 1, got {self.confirmations}")
        if self.minimum_target_x >= self.trigger_distance:
            raise ValueError("minimum_target_x must be below trigger_distance")


@dataclass(frozen=True, slots=True)
class ApproachOutput:
    """One update's result; goal, distance and stand-off are None while idle.

    event names what happened on this update ("" when nothing did): started, reached,
    dwell_complete, lost, blind_too_long, too_close, blocked, cancelled. stop_pose says how
    the stand-off was chosen (a StopPose value, "" while idle).
    """

    state: ApproachState
    command: tuple[float, float]
    goal: tuple[float, float] | None
    distance_to_goal: float | None
    target_id: int | None
    goal_heading: float | None = None
    event: str = ""
    stand_off: float | None = None
    stop_pose: str = ""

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
    stand_off: float
    stop_pose: StopPose = StopPose.NOMINAL
    blind_distance: float = 0.0
    stalled_since: float | None = None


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
# A stop line more askew than this is left to the goal-line law (a lane is y = a x + b).
_MAXIMUM_PLANNER_HEADING = math.radians(60.0)
# Obstacle points this close outside the target's box are the target (detection noise).
_TARGET_GROWTH = 0.1
# Slower than this, the planner is holding the rover still [m/s].
_STALLED_SPEED = 0.01


class TargetApproach:
    """The target approach state machine, its stop pose and its goal-pose controller.

    planner, when given, drives the approach whenever a recent row corridor is known (see the
    module docstring); it must be this approach's own instance, not the row follower's.
    """

    def __init__(self, config: TargetApproachConfig | None = None,
                 planner: LanePlanner | None = None) -> None:
        self.config = config or TargetApproachConfig()
        self.config.validate()
        self.planner = planner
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
        self._corridor: RowCorridor | None = None
        self._corridor_time = -math.inf
        # (time, command applied over the period ending then), for the command dead time.
        self._applied_history: deque[tuple[float, tuple[float, float]]] = deque()
        self._reset_planner()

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
        corridor: RowCorridor | None = None,
    ) -> ApproachOutput:
        """Advance by one control period.

        applied_command is the (v, omega) the rover executed since the previous update (the last
        published command when nothing better is known) and dt how long it did; dt defaults to
        the time since the previous update. detections are those of the camera frames that
        arrived since the previous update: an empty list is normal between frames, and passing
        a frame twice would count it twice. lane, when the row detector has one, aligns the
        stop heading with the row. corridor is a new row view, in the current rover frame;
        pass it once per camera frame (None in between): it is dead-reckoned until the next.
        """
        now = self._sanitised_time(now)
        elapsed = self._elapsed(now, dt)
        applied = _command_pair(applied_command)
        self._dead_reckon(self._executed(now, applied), elapsed)
        fresh_view = self._accept_corridor(corridor, now)
        if lane is not None and lane.is_finite() and self._track is not None:
            self._align_with_lane(lane)
        if fresh_view and self.state is ApproachState.APPROACHING and self._fully_visible(
                self._track):
            # Fixed once the target is out of view: at blind speed, a late move of the stop
            # line could no longer be driven out before the stop.
            self._update_stand_off(self.config.stand_off_gain)
        usable = [d for d in detections if _usable(d, self.config.minimum_confidence)]
        if self.state is ApproachState.DONE:
            self.state = ApproachState.IDLE
        if self.state is ApproachState.IDLE:
            return self._update_idle(now, usable, applied, lane)
        if self.state is ApproachState.APPROACHING:
            return self._update_approaching(now, usable, elapsed, applied)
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
        return self._update_approaching(now, [], 0.0, _command_pair(applied_command),
                                        event="started")

    def _update_approaching(self, now: float, detections: list[TargetDetection],
                            elapsed: float, applied: tuple[float, float],
                            event: str = "") -> ApproachOutput:
        track = self._track
        assert track is not None
        matched = self._associate(detections)
        if matched is not None:
            track.last_seen = now
            if self._fully_visible(track):
                self._refine(matched)
        abort = self._abort_reason(now)
        if abort:
            if abort in ("too_close", "blocked"):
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
            self._reset_planner()
            return self._output(_STOPPED, event or "reached")
        if self._planner_can_drive(now, heading):
            command = self._planned_command(now, (goal_x, goal_y, heading), along, elapsed,
                                            applied)
        else:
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
            stand_off=self.config.stand_off,
        )
        self._update_stand_off(1.0)
        self._candidate = None
        self._target_id += 1
        self.state = ApproachState.APPROACHING
        linear, _ = _command_pair(applied_command)
        self._last_command = (clamp(linear, 0.0, self.config.maximum_linear_speed), 0.0)
        self._reset_planner()

    def _abort(self) -> None:
        self.state = ApproachState.IDLE
        self._track = None
        self._candidate = None
        self._last_command = _STOPPED
        self._reset_planner()

    def _reset_planner(self) -> None:
        """Another controller drove in between: no warm start, no held plan."""
        self._planned: tuple[float, float] | None = None
        self._plan_time = -math.inf
        if self.planner is not None:
            self.planner.reset()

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
        planned_gap = track.stand_off - 0.5 * (config.rover_width + track.width)
        if self._clearance(track) < 0.5 * min(config.safety_margin, planned_gap):
            # The plan keeps this gap; half of it left means the estimate went wrong.
            return "too_close"
        if track.stalled_since is not None and now - track.stalled_since > (
                config.blocked_timeout):
            return "blocked"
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
        # A size of 0 is unknown (a targets/point detector): it must not shrink the box.
        if detection.size[1] > 0.0:
            track.width += gain * (_plausible_extent(detection.size[1]) - track.width)
        if detection.size[0] > 0.0:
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
        error = wrap_angle(lane.middle.angle - track.row_heading)
        track.row_heading += self.config.lane_heading_gain * error

    # ------------------------------------------------------------ dead reckoning
    def _executed(self, now: float, applied: tuple[float, float]) -> tuple[float, float]:
        """The command the wheels were following over this period: the one applied
        command_delay earlier, since a command reaches them only after that dead time."""
        history = self._applied_history
        if history and now < history[-1][0]:
            history.clear()  # a clock that jumped back (sim reset)
        history.append((now, applied))
        executed_at = now - self.config.command_delay
        while len(history) > 1 and history[1][0] < executed_at:
            history.popleft()
        return history[0][1] if history[0][0] >= executed_at or len(history) == 1 else (
            history[1][1])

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
        motion = integrate_pose(ORIGIN_POSE, self._velocity[0], self._velocity[1], elapsed)
        distance = math.hypot(motion[0], motion[1])
        track = self._track
        if track is not None:
            track.x, track.y = point_to_frame(track.x, track.y, motion)
            track.row_heading = wrap_angle(track.row_heading - motion[2])
            track.variance += self.config.dead_reckoning_noise**2 * distance
            if not self._fully_visible(track):
                track.blind_distance += distance
        if self._candidate is not None:
            candidate = self._candidate
            candidate.x, candidate.y = point_to_frame(candidate.x, candidate.y, motion)
        for visited in self._visited:
            visited[0], visited[1] = point_to_frame(visited[0], visited[1], motion)
            visited[2] += distance
        self._visited = [v for v in self._visited
                        if v[2] <= self.config.visited_forget_distance]
        if self._corridor is not None:
            self._corridor = _corridor_in_frame(self._corridor, motion)

    # ---------------------------------------------------------------- corridor
    def _accept_corridor(self, corridor: RowCorridor | None, now: float) -> bool:
        """Keep a new row view if it is usable, with the obstacles in the path it cannot see.

        The camera sees nothing closer than 0.65 m ahead: a post in the rover's path vanishes
        from view just before it is reached. Points remembered from earlier views stay while
        they are out of view, ahead of the footprint and within its width. Points beside the
        path are not kept: the planner keeps its centre R from every point, and canopy leaning
        into a 1.5 m row, remembered beside the rover, would block the stop pose. True when
        a view was kept.
        """
        usable = _usable_corridor(corridor)
        if usable is None:
            return False
        previous = self._corridor.obstacles if self._corridor is not None else np.zeros((0, 2))
        remembered = previous[self._blind_in_path(previous)]
        self._corridor = RowCorridor(usable.borders, np.vstack((usable.obstacles, remembered)))
        self._corridor_time = now
        return True

    def _blind_in_path(self, points: np.ndarray) -> np.ndarray:
        """Mask of points out of the camera's view, ahead of the footprint, within its width
        and within the horizon the planner can reach."""
        if not len(points):
            return np.zeros(0, dtype=bool)
        config = self.config
        forward = points[:, 0] - config.camera_x
        distance = np.hypot(forward, points[:, 1])
        in_view = ((distance >= config.minimum_view_range)
                   & (distance <= config.maximum_view_range)
                   & (np.abs(np.arctan2(points[:, 1], forward))
                      <= math.radians(config.view_half_angle_deg)))
        ahead = (points[:, 0] > 0.5 * config.rover_length) & (
            points[:, 0] <= config.obstacle_memory_distance)
        in_path = np.abs(points[:, 1]) < 0.5 * config.rover_width
        return ~in_view & ahead & in_path

    def _fresh_corridor(self, now: float) -> RowCorridor | None:
        if self._corridor is None or now - self._corridor_time > self.config.corridor_timeout:
            return None
        return self._corridor

    def _far_gap(self) -> float | None:
        """Distance from the target's centre to the row border on the rover's side of it,
        or None when no border is known there (no view, or a border on the wrong side)."""
        track = self._track
        assert track is not None
        corridor = self._corridor
        if corridor is None or corridor.borders is None:
            return None
        far = corridor.borders.left if track.side > 0.0 else corridor.borders.right
        gap = -track.side * far.signed_distance(track.x, track.y)
        return gap if gap > 0.0 else None

    def _update_stand_off(self, gain: float) -> None:
        """Blend the stand-off toward the one this row view allows; gain 1 sets it."""
        track = self._track
        assert track is not None
        config = self.config
        stand_off, kind = stop_stand_off(
            config.stand_off, 0.5 * track.width, 0.5 * config.rover_width,
            config.safety_margin, self._far_gap(), config.minimum_target_gap)
        track.stand_off += gain * (stand_off - track.stand_off)
        track.stop_pose = kind

    # -------------------------------------------------------------- controller
    def _goal(self) -> tuple[float, float, float]:
        """Stop pose beside the target: along the row by along_offset, across it by the
        stand-off chosen in the row corridor (see stop_stand_off)."""
        track = self._track
        assert track is not None
        config = self.config
        stand_off = track.stand_off
        heading = track.row_heading
        cosine, sine = math.cos(heading), math.sin(heading)
        lateral = track.side * stand_off
        return (track.x + cosine * config.along_offset - sine * lateral,
                track.y + sine * config.along_offset + cosine * lateral,
                heading)

    def _planner_can_drive(self, now: float, heading: float) -> bool:
        """A planner, a recent row view, and a stop line the planner's lane can express."""
        return (self.planner is not None and self._fresh_corridor(now) is not None
                and abs(wrap_angle(heading)) < _MAXIMUM_PLANNER_HEADING)

    def _planned_command(self, now: float, goal: tuple[float, float, float], along: float,
                         elapsed: float, applied: tuple[float, float]) -> tuple[float, float]:
        """The planner's command toward the stop pose's line, capped by the stop profile."""
        config = self.config
        speed_cap = self._profile_speed(along, elapsed)
        since = now - self._plan_time
        if self._planned is None or not 0.0 <= since < config.planner_period:
            self._planned = self._plan(now, goal, along, speed_cap, applied, since)
            self._plan_time = now
        linear, angular = self._planned
        command = _finite_command(min(linear, speed_cap), angular, config)
        self._note_progress(now, command[0])
        self._last_command = command
        return command

    def _plan(self, now: float, goal: tuple[float, float, float], along: float,
              speed_cap: float, applied: tuple[float, float], since: float
              ) -> tuple[float, float]:
        """One planner step; between steps its command is held, at most at the speed cap,
        which keeps the optimiser at its own time step instead of the 20 Hz control rate.

        The row borders and the obstacle points constrain the plan as they do when following
        the row; the target's own points are left out, because the stop pose already keeps
        the gap to it and, in a narrow lane, that gap can be below the planner's margin.
        """
        config = self.config
        corridor = self._fresh_corridor(now)
        assert corridor is not None and self.planner is not None and self._track is not None
        limits = VelocityLimits(0.0, speed_cap, config.maximum_angular_speed)
        obstacles = corridor.obstacles[~_inside_target(corridor.obstacles, self._track)]
        lane = _pursuit_lane(goal, along, config.pursuit_distance, config.goal_lane_half_width)
        elapsed = since if 0.0 <= since <= _MAXIMUM_STEP else None
        try:
            result = self.planner.step(lane, corridor.borders, obstacles,
                                       previous_command=applied, elapsed=elapsed,
                                       limits=limits)
            return _command_pair(result.command)
        except Exception:  # a planner must never take the control loop down with it
            return _STOPPED

    def _note_progress(self, now: float, linear: float) -> None:
        """Start (or clear) the blocked clock: the planner holds the rover still, though the
        stop profile never asks for less than the creep speed before the stop."""
        track = self._track
        assert track is not None
        stalled = linear < max(0.5 * self.config.creep_speed, _STALLED_SPEED)
        if not stalled:
            track.stalled_since = None
        elif track.stalled_since is None:
            track.stalled_since = now

    def _command(self, along: float, lateral: float, heading_error: float,
                 elapsed: float) -> tuple[float, float]:
        """Speed from the stop profile, turn rate from a Lyapunov path law on the goal line.

        With V = k_y e^2 / 2 + (1 - cos(psi)), the curvature kappa = -k_y e - k_psi sin(psi)
        gives dV/ds = -k_psi sin(psi)^2 <= 0 per metre travelled, so the lateral convergence
        does not depend on the speed and slowing down at the stop cannot make it oscillate.
        """
        config = self.config
        linear = self._profile_speed(along, elapsed)
        error = clamp(lateral, -config.maximum_lateral_error, config.maximum_lateral_error)
        curvature = -config.lateral_gain * error - config.heading_gain * math.sin(heading_error)
        curvature = clamp(curvature, -config.maximum_curvature, config.maximum_curvature)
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

        From blind_settle_distance before the target leaves the camera's view, the speed is
        at most blind_speed: the stop is dead-reckoned, and every speed change while blind
        moves it by the error in command_delay times the change (a command reached the
        simulated wheels 0.25-0.35 s after it was sent on the loaded two-core machine, 0.1 m
        from full speed). Braking to blind_speed in view lets the detections correct it.
        """
        config = self.config
        remaining = max(0.0, along - config.position_tolerance)
        slow_from = self._leaves_view_at() + config.blind_settle_distance
        blind_braking = config.blind_speed**2 + 2.0 * config.deceleration * max(
            along - slow_from, 0.0)
        speed = min(config.maximum_linear_speed,
                    math.sqrt(2.0 * config.deceleration * remaining),
                    math.sqrt(blind_braking),
                    config.final_approach_gain * along)
        speed = max(speed, config.creep_speed)
        previous = self._last_command[0]
        step = max(elapsed, 0.0)
        # Twice the profile's braking: the profile itself is met, a jump of the goal is not.
        return clamp(speed, previous - 2.0 * config.deceleration * step,
                     previous + config.acceleration * step)

    def _leaves_view_at(self) -> float:
        """Distance to the stop at which the target's far outer corner leaves the field of
        view, for a rover on the stop line heading along the row."""
        track = self._track
        assert track is not None
        config = self.config
        lateral = track.stand_off + 0.5 * track.width
        return (config.camera_x + 0.5 * track.length - config.along_offset
                + lateral / math.tan(math.radians(config.view_half_angle_deg)))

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
        track = self._track
        return ApproachOutput(self.state, command, (goal_x, goal_y), math.hypot(goal_x, goal_y),
                              self._target_id, heading, event, track.stand_off,
                              track.stop_pose.value)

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
        return clamp(elapsed, 0.0, _MAXIMUM_STEP)


# ------------------------------------------------------------------- stop pose
def stop_stand_off(nominal: float, target_half_width: float, rover_half_width: float,
                   margin: float, far_gap: float | None, minimum_target_gap: float
                   ) -> tuple[float, StopPose]:
    """Stand-off (target centre to rover centre, across the row) and how it was chosen.

    The footprint must keep `margin` to the target (stand-off >= target + rover half widths +
    margin) and to the far row border (stand-off <= far_gap - rover half width - margin). The
    nominal stand-off is kept inside that interval, or clamped into it; when the lane is too
    narrow for the interval to exist, the pose with equal gaps to both is the one that is
    furthest from hitting either, but never closer than minimum_target_gap to the target.
    far_gap None (no border seen) only widens the stand-off to clear the target.
    """
    low = target_half_width + rover_half_width + margin
    if far_gap is None:
        stand_off = max(nominal, low)
        return stand_off, StopPose.NOMINAL if stand_off == nominal else StopPose.CLAMPED
    high = far_gap - rover_half_width - margin
    if low <= high:
        stand_off = clamp(nominal, low, high)
        return stand_off, StopPose.NOMINAL if stand_off == nominal else StopPose.CLAMPED
    floor = target_half_width + rover_half_width + minimum_target_gap
    return max(0.5 * (low + high), floor), StopPose.INFEASIBLE


def _pursuit_lane(goal: tuple[float, float, float], along: float, pursuit_distance: float,
                  half_width: float) -> Lane:
    """A lane from the rover toward the stop pose's line, joining it pursuit_distance ahead.

    The stop line itself as the lane would make the planner close a lateral offset within its
    one-metre horizon (a 0.25 m offset gave 20 degree swings in a 1.1 m lane); aiming at a
    point pursuit_distance ahead on the stop line closes it over that distance instead, as
    pure pursuit does, and aligns with the row as the offset vanishes.
    """
    goal_x, goal_y, heading = goal
    cosine, sine = math.cos(heading), math.sin(heading)
    aim_x = goal_x + (pursuit_distance - along) * cosine
    aim_y = goal_y + (pursuit_distance - along) * sine
    centre = Line(aim_y / aim_x, 0.0) if aim_x > 1e-3 else Line(math.tan(heading), 0.0)
    return Lane(centre.shifted(half_width), centre.shifted(-half_width))


def _inside_target(points: np.ndarray, track: _Track) -> np.ndarray:
    """Mask of the points that belong to the target: inside its footprint, grown a little."""
    if not len(points):
        return np.zeros(0, dtype=bool)
    cosine, sine = math.cos(track.row_heading), math.sin(track.row_heading)
    dx, dy = points[:, 0] - track.x, points[:, 1] - track.y
    along = np.abs(cosine * dx + sine * dy)
    across = np.abs(-sine * dx + cosine * dy)
    return (along <= 0.5 * track.length + _TARGET_GROWTH) & (
        across <= 0.5 * track.width + _TARGET_GROWTH)


def _usable_corridor(corridor: RowCorridor | None) -> RowCorridor | None:
    """The corridor with finite borders and only its finite obstacle points, or None."""
    if corridor is None or not isinstance(corridor, RowCorridor):
        return None
    borders = corridor.borders
    if not isinstance(borders, Lane) or not borders.is_finite():
        return None
    try:
        points = np.asarray(corridor.obstacles, dtype=float).reshape(-1, 2)
    except (TypeError, ValueError):
        return None
    return RowCorridor(borders, points[np.all(np.isfinite(points), axis=1)])


def _corridor_in_frame(corridor: RowCorridor, motion: tuple[float, float, float]
                       ) -> RowCorridor:
    borders = lane_in_frame(corridor.borders, motion) if corridor.borders is not None else None
    points = to_frame(corridor.obstacles, motion) if len(corridor.obstacles) else (
        corridor.obstacles)
    return RowCorridor(borders, points)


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
    return clamp(extent, 0.1, 1.0)


def _goal_errors(goal_x: float, goal_y: float, heading: float) -> tuple[float, float, float]:
    """Distance left along the goal line, the rover's offset from it (+ left) and its
    heading relative to it."""
    cosine, sine = math.cos(heading), math.sin(heading)
    along = goal_x * cosine + goal_y * sine
    lateral = goal_x * sine - goal_y * cosine
    return along, lateral, wrap_angle(-heading)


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
    linear = clamp(_finite_or_zero(linear), 0.0, config.maximum_linear_speed)
    angular = clamp(_finite_or_zero(angular), -config.maximum_angular_speed,
                    config.maximum_angular_speed)
    return linear, angular
