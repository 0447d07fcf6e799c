"""The approach's commands: a stop profile caps the speed, and a planner or a path law steers.

With a lane planner (the row follower's NMPC, its own instance) and a recent row corridor,
the planner drives toward the stop pose's line under the row's keep-in and obstacle
constraints; otherwise a Lyapunov path law on the goal line does. Either way every command is
finite, forward only and within the approach's limits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from vineyard_nav.core.approach_config import LanePlanner, RowCorridor, TargetApproachConfig
from vineyard_nav.core.approach_geometry import (
    CameraView,
    GoalErrors,
    TargetTrack,
    inside_target,
    pursuit_lane,
)
from vineyard_nav.core.nmpc_config import VelocityLimits
from vineyard_nav.core.pose import Pose, clamp, wrap_angle

STOPPED = (0.0, 0.0)
# twist_mux on Clearpath rovers drops a command 0.5 s after it was sent.
MAXIMUM_STEP = 0.5
# A stop line more askew than this is left to the goal-line law (a lane is y = a x + b).
MAXIMUM_PLANNER_HEADING = math.radians(60.0)
# Slower than this, the planner is holding the rover still [m/s].
STALLED_SPEED = 0.01


class ApproachDriver:
    """Commands toward the stop pose, and the planner's held plan between its steps.

    last_command is the command given last (the stop profile limits the change from it); the
    state machine sets it when another controller drove in between.
    """

    def __init__(self, config: TargetApproachConfig, planner: LanePlanner | None) -> None:
        self.config = config
        self.planner = planner
        self.view = CameraView.of(config)
        self.last_command = STOPPED
        self.reset_plan()

    def reset_plan(self) -> None:
        """Another controller drove in between: no warm start, no held plan."""
        self._planned: tuple[float, float] | None = None
        self._plan_time = -math.inf
        if self.planner is not None:
            self.planner.reset()

    def command(self, now: float, track: TargetTrack, goal: Pose, errors: GoalErrors,
                corridor: RowCorridor | None, elapsed: float, applied: tuple[float, float]
                ) -> tuple[float, float]:
        """The planner's command with a fresh corridor and a stop line it can express, else
        the goal-line law's."""
        if (self.planner is not None and corridor is not None
                and abs(wrap_angle(goal[2])) < MAXIMUM_PLANNER_HEADING):
            return self._planned_command(now, track, goal, errors.along, corridor, elapsed,
                                         applied)
        return self._goal_line_command(track, errors, elapsed)

    # -------------------------------------------------------------- planner
    def _planned_command(self, now: float, track: TargetTrack, goal: Pose, along: float,
                         corridor: RowCorridor, elapsed: float, applied: tuple[float, float]
                         ) -> tuple[float, float]:
        """The planner's command toward the stop pose's line, capped by the stop profile."""
        config = self.config
        speed_cap = self._profile_speed(track, along, elapsed)
        since = now - self._plan_time
        if self._planned is None or not 0.0 <= since < config.planner_period:
            self._planned = self._plan(track, goal, along, corridor, speed_cap, applied, since)
            self._plan_time = now
        linear, angular = self._planned
        command = finite_command(min(linear, speed_cap), angular, config)
        self._note_progress(track, now, command[0])
        self.last_command = command
        return command

    def _plan(self, track: TargetTrack, goal: Pose, along: float, corridor: RowCorridor,
              speed_cap: float, applied: tuple[float, float], since: float
              ) -> tuple[float, float]:
        """One planner step; between steps its command is held, at most at the speed cap,
        which keeps the optimiser at its own time step instead of the 20 Hz control rate.

        The row borders and the obstacle points constrain the plan as they do when following
        the row; the target's own points are left out, because the stop pose already keeps
        the gap to it and, in a narrow lane, that gap can be below the planner's margin.
        """
        config = self.config
        assert self.planner is not None
        limits = VelocityLimits(0.0, speed_cap, config.maximum_angular_speed)
        obstacles = corridor.obstacles[~inside_target(corridor.obstacles, track)]
        lane = pursuit_lane(goal, along, config.pursuit_distance, config.goal_lane_half_width)
        elapsed = since if 0.0 <= since <= MAXIMUM_STEP else None
        try:
            result = self.planner.step(lane, corridor.borders, obstacles,
                                       previous_command=applied, elapsed=elapsed,
                                       limits=limits)
            return command_pair(result.command)
        except Exception:  # a planner must never take the control loop down with it
            return STOPPED

    def _note_progress(self, track: TargetTrack, now: float, linear: float) -> None:
        """Start (or clear) the blocked clock: the planner holds the rover still, though the
        stop profile never asks for less than the creep speed before the stop."""
        stalled = linear < max(0.5 * self.config.creep_speed, STALLED_SPEED)
        if not stalled:
            track.stalled_since = None
        elif track.stalled_since is None:
            track.stalled_since = now

    # -------------------------------------------------------------- goal-line law
    def _goal_line_command(self, track: TargetTrack, errors: GoalErrors, elapsed: float
                           ) -> tuple[float, float]:
        """Speed from the stop profile, turn rate from a Lyapunov path law on the goal line.

        With V = k_y e^2 / 2 + (1 - cos(psi)), the curvature kappa = -k_y e - k_psi sin(psi)
        gives dV/ds = -k_psi sin(psi)^2 <= 0 per metre travelled, so the lateral convergence
        does not depend on the speed and slowing down at the stop cannot make it oscillate.
        """
        config = self.config
        linear = self._profile_speed(track, errors.along, elapsed)
        error = clamp(errors.lateral, -config.maximum_lateral_error,
                      config.maximum_lateral_error)
        curvature = -config.lateral_gain * error - config.heading_gain * math.sin(
            errors.heading)
        curvature = clamp(curvature, -config.maximum_curvature, config.maximum_curvature)
        angular = linear * curvature
        if abs(angular) > config.maximum_angular_speed:
            # Keep the path, not the speed: slow down until the turn rate fits.
            linear = config.maximum_angular_speed / abs(curvature)
            angular = math.copysign(config.maximum_angular_speed, angular)
        command = finite_command(linear, angular, config)
        self.last_command = command
        return command

    def _profile_speed(self, track: TargetTrack, along: float, elapsed: float) -> float:
        """Limited acceleration, braking at `deceleration`, linear in distance at the end.

        The square-root braking curve alone has infinite gain at the stop; the final linear
        part (gain ~1/s) stays overdamped with an actuator lag up to a quarter second.

        From blind_settle_distance before the target leaves the camera's view, the speed is
        at most blind_speed: the stop is dead-reckoned, and every speed change while blind
        moves it by the error in command_delay times the change. Braking to blind_speed in
        view lets the detections correct it.
        """
        config = self.config
        remaining = max(0.0, along - config.position_tolerance)
        slow_from = (self.view.leaves_view_at(track, config.along_offset)
                     + config.blind_settle_distance)
        blind_braking = config.blind_speed**2 + 2.0 * config.deceleration * max(
            along - slow_from, 0.0)
        speed = min(config.maximum_linear_speed,
                    math.sqrt(2.0 * config.deceleration * remaining),
                    math.sqrt(blind_braking),
                    config.final_approach_gain * along)
        speed = max(speed, config.creep_speed)
        previous = self.last_command[0]
        step = max(elapsed, 0.0)
        # Twice the profile's braking: the profile itself is met, a jump of the goal is not.
        return clamp(speed, previous - 2.0 * config.deceleration * step,
                     previous + config.acceleration * step)


# ------------------------------------------------------------------- commands
def command_pair(command: Sequence[float] | None) -> tuple[float, float]:
    """(v, omega) from whatever the caller had, zeros where it was missing or not finite."""
    try:
        values = [float(value) for value in command][:2]  # type: ignore[union-attr]
    except (TypeError, ValueError):
        values = []
    values += [0.0] * (2 - len(values))
    return finite_or_zero(values[0]), finite_or_zero(values[1])


def finite_or_none(value: float | None) -> float | None:
    try:
        value = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def finite_or_zero(value: float) -> float:
    finite = finite_or_none(value)
    return 0.0 if finite is None else finite


def finite_command(linear: float, angular: float, config: TargetApproachConfig
                   ) -> tuple[float, float]:
    """The last line of defence: finite and inside (v_max, omega_max), forward only."""
    linear = clamp(finite_or_zero(linear), 0.0, config.maximum_linear_speed)
    angular = clamp(finite_or_zero(angular), -config.maximum_angular_speed,
                    config.maximum_angular_speed)
    return linear, angular
