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
without a recent row view) a path law on the goal line drives (core.approach_driver).

States: idle -> approaching -> holding -> done -> idle (ready for the next target). The stop
pose and the camera's view are in core.approach_geometry, the settings in
core.approach_config.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.approach_config import (
    ApproachOutput,
    ApproachState,
    LanePlanner,
    RowCorridor,
    StopSide,
    TargetApproachConfig,
)
from vineyard_nav.core.approach_driver import (
    MAXIMUM_STEP,
    STOPPED,
    ApproachDriver,
    command_pair,
    finite_or_none,
)
from vineyard_nav.core.approach_geometry import (
    CameraView,
    TargetTrack,
    blind_in_path,
    corridor_in_frame,
    far_gap,
    footprint_gap,
    goal_errors,
    stop_goal,
    stop_stand_off,
    usable_corridor,
)
from vineyard_nav.core.geometry import Lane
from vineyard_nav.core.pose import (
    ORIGIN_POSE,
    Pose,
    clamp,
    integrate_pose,
    point_to_frame,
    wrap_angle,
)
from vineyard_nav.core.targets import TargetDetection


@dataclass(slots=True)
class _Candidate:
    """A detection waiting for confirmation before an approach starts."""

    x: float
    y: float
    count: int
    last_seen: float


class TargetApproach:
    """The target approach state machine: selection, tracking, dead reckoning, stop pose.

    planner, when given, drives the approach whenever a recent row corridor is known (see the
    module docstring); it must be this approach's own instance, not the row follower's.
    """

    def __init__(self, config: TargetApproachConfig | None = None,
                 planner: LanePlanner | None = None) -> None:
        self.config = config or TargetApproachConfig()
        self.config.validate()
        self.view = CameraView.of(self.config)
        self._driver = ApproachDriver(self.config, planner)
        self.reset()

    @property
    def planner(self) -> LanePlanner | None:
        return self._driver.planner

    # ------------------------------------------------------------------ public
    def reset(self) -> None:
        """Forget everything, the visited targets included."""
        self.state = ApproachState.IDLE
        # Visited targets as [x, y, distance driven since the visit], in the rover frame.
        self._visited: list[list[float]] = []
        self._track: TargetTrack | None = None
        self._candidate: _Candidate | None = None
        self._target_id = 0
        self._hold_start = 0.0
        self._driver.last_command = STOPPED
        self._velocity = STOPPED
        self._last_now: float | None = None
        self._corridor: RowCorridor | None = None
        self._corridor_time = -math.inf
        # (time, command applied over the period ending then), for the command dead time.
        self._applied_history: deque[tuple[float, tuple[float, float]]] = deque()
        self._driver.reset_plan()

    @property
    def visited(self) -> tuple[tuple[float, float], ...]:
        """Where the targets already served are now, in the current rover frame."""
        return tuple((x, y) for x, y, _ in self._visited)

    def cancel(self) -> ApproachOutput:
        """Abandon the current approach (e.g. the mission changed); the target is not visited."""
        self._abort()
        return self._output(STOPPED, "cancelled")

    def update(
        self,
        now: float,
        detections: Iterable[TargetDetection],
        applied_command: Sequence[float] = STOPPED,
        dt: float | None = None,
        lane: Lane | None = None,
        corridor: RowCorridor | None = None,
        measured_motion: Pose | None = None,
    ) -> ApproachOutput:
        """Advance by one control period.

        applied_command is the (v, omega) the rover executed since the previous update (the last
        published command when nothing better is known) and dt how long it did; dt defaults to
        the time since the previous update. detections are those of the camera frames that
        arrived since the previous update: an empty list is normal between frames, and passing
        a frame twice would count it twice. lane, when the row detector has one, aligns the
        stop heading with the row. corridor is a new row view, in the current rover frame;
        pass it once per camera frame (None in between): it is dead-reckoned until the next.
        measured_motion, when odometry measured it, is the rover's pose now in its frame at
        the previous update: it replaces the command model, which cannot know how a guard
        stop, a twist_mux lock or the drive's acceleration limit changed the motion.
        """
        now = self._sanitised_time(now)
        elapsed = self._elapsed(now, dt)
        applied = command_pair(applied_command)
        self._dead_reckon(self._executed(now, applied), elapsed, measured_motion)
        fresh_view = self._accept_corridor(corridor, now)
        if lane is not None and lane.is_finite() and self._track is not None:
            self._align_with_lane(lane)
        if fresh_view and self.state is ApproachState.APPROACHING and self.view.sees_whole(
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
            return self._output(STOPPED)
        nearest = min(eligible, key=lambda d: math.hypot(d.position[0], d.position[1]))
        x, y = nearest.position[0], nearest.position[1]
        if candidate is not None and math.hypot(x - candidate.x, y - candidate.y) \
                <= self.config.association_gate:
            candidate.x, candidate.y, candidate.count = x, y, candidate.count + 1
            candidate.last_seen = now
        else:
            candidate = self._candidate = _Candidate(x, y, 1, now)
        if candidate.count < self.config.confirmations:
            return self._output(STOPPED)
        self._start(now, nearest, applied_command, lane)
        return self._update_approaching(now, [], 0.0, command_pair(applied_command),
                                        event="started")

    def _update_approaching(self, now: float, detections: list[TargetDetection],
                            elapsed: float, applied: tuple[float, float],
                            event: str = "") -> ApproachOutput:
        track = self._track
        assert track is not None
        matched = self._associate(detections)
        if matched is not None:
            track.last_seen = now
            if self.view.sees_whole(track):
                self._refine(matched)
        abort = self._abort_reason(now)
        if abort:
            if abort in ("too_close", "blocked"):
                self._remember(track.x, track.y)
            self._abort()
            return self._output(STOPPED, abort)
        goal = stop_goal(track, self.config.along_offset)
        errors = goal_errors(goal)
        # Stop commanding when what is left is what the rover will still coast.
        coasting = max(self._velocity[0], 0.0) * self.config.actuator_time_constant
        if errors.along <= self.config.position_tolerance + coasting:
            self.state = ApproachState.HOLDING
            self._hold_start = now
            self._driver.reset_plan()
            return self._output(STOPPED, event or "reached")
        command = self._driver.command(now, track, goal, errors, self._fresh_corridor(now),
                                       elapsed, applied)
        return self._output(command, event)

    def _update_holding(self, now: float) -> ApproachOutput:
        self._hold_start = min(self._hold_start, now)  # a clock that jumped back (sim reset)
        if now - self._hold_start < self.config.dwell_time:
            return self._output(STOPPED)
        track = self._track
        assert track is not None
        self._remember(track.x, track.y)
        self.state = ApproachState.DONE
        output = self._output(STOPPED, "dwell_complete")
        self._track = None
        return output

    # ----------------------------------------------------------- transitions
    def _start(self, now: float, detection: TargetDetection, applied_command: Sequence[float],
               lane: Lane | None) -> None:
        x, y = detection.position[0], detection.position[1]
        row_heading = lane.middle.angle if lane is not None and lane.is_finite() else 0.0
        self._track = TargetTrack(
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
        linear, _ = command_pair(applied_command)
        self._driver.last_command = (clamp(linear, 0.0, self.config.maximum_linear_speed), 0.0)
        self._driver.reset_plan()

    def _abort(self) -> None:
        self.state = ApproachState.IDLE
        self._track = None
        self._candidate = None
        self._driver.last_command = STOPPED
        self._driver.reset_plan()

    def _abort_reason(self, now: float) -> str:
        """Why the approach cannot go on, or "" when it can."""
        track = self._track
        assert track is not None
        config = self.config
        # Only while the whole box is in view: a clipped box may legitimately go undetected.
        if self.view.sees_whole(track) and now - track.last_seen > config.lost_timeout:
            return "lost"
        if track.blind_distance > config.maximum_blind_distance:
            return "blind_too_long"
        planned_gap = track.stand_off - 0.5 * (config.rover_width + track.width)
        gap = footprint_gap(track, config.rover_length, config.rover_width)
        if gap < 0.5 * min(config.safety_margin, planned_gap):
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

    def _dead_reckon(self, applied_command: Sequence[float], elapsed: float,
                     measured_motion: Pose | None = None) -> None:
        """Move everything remembered into the new rover frame.

        Without a measured motion, the applied command is passed through a first-order
        actuator model: a rover that is told to stop keeps rolling for about one time
        constant, and ignoring that is a few centimetres of error over the blind stretch.
        """
        if measured_motion is not None and all(math.isfinite(v) for v in measured_motion):
            motion = measured_motion
            if elapsed > 0.0:
                forward = math.copysign(math.hypot(motion[0], motion[1]), motion[0])
                self._velocity = (forward / elapsed, motion[2] / elapsed)
        else:
            linear, angular = command_pair(applied_command)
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
            if not self.view.sees_whole(track):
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
            self._corridor = corridor_in_frame(self._corridor, motion)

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
        usable = usable_corridor(corridor)
        if usable is None:
            return False
        previous = self._corridor.obstacles if self._corridor is not None else np.zeros((0, 2))
        remembered = previous[blind_in_path(previous, self.view, self.config)]
        self._corridor = RowCorridor(usable.borders, np.vstack((usable.obstacles, remembered)))
        self._corridor_time = now
        return True

    def _fresh_corridor(self, now: float) -> RowCorridor | None:
        if self._corridor is None or now - self._corridor_time > self.config.corridor_timeout:
            return None
        return self._corridor

    def _update_stand_off(self, gain: float) -> None:
        """Blend the stand-off toward the one this row view allows; gain 1 sets it."""
        track = self._track
        assert track is not None
        config = self.config
        borders = self._corridor.borders if self._corridor is not None else None
        stand_off, kind = stop_stand_off(
            config.stand_off, 0.5 * track.width, 0.5 * config.rover_width,
            config.safety_margin, far_gap(track, borders), config.minimum_target_gap)
        track.stand_off += gain * (stand_off - track.stand_off)
        track.stop_pose = kind

    # ----------------------------------------------------------------- output
    def _output(self, command: tuple[float, float], event: str = "") -> ApproachOutput:
        if self._track is None or self.state is ApproachState.IDLE:
            # An abort still says which target it gave up on.
            target_id = self._target_id if event else None
            return ApproachOutput(self.state, command, None, None, target_id, None, event)
        track = self._track
        goal_x, goal_y, heading = stop_goal(track, self.config.along_offset)
        return ApproachOutput(self.state, command, (goal_x, goal_y), math.hypot(goal_x, goal_y),
                              self._target_id, heading, event, track.stand_off,
                              track.stop_pose.value)

    def _sanitised_time(self, now: float) -> float:
        value = finite_or_none(now)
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
            elapsed = finite_or_none(dt) or 0.0
        else:
            elapsed = now - previous if previous is not None else 0.0
        return clamp(elapsed, 0.0, MAXIMUM_STEP)


# -------------------------------------------------------------------- detections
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
