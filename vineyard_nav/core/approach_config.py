"""The target approach's settings and the small types it shares with the nodes and tests.

Cheap to import (no optimiser): the target_approach node declares its parameters from
TargetApproachConfig, and the row corridor and the approach's output cross the node
boundary as these types.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from vineyard_nav.core.geometry import Lane
from vineyard_nav.core.nmpc_config import VelocityLimits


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
