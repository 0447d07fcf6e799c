"""The target approach's settings and the small types it shares with the nodes and tests.

Cheap to import (no optimiser): the target_approach node declares its parameters from
TargetApproachConfig, and the row corridor and the approach's output cross the node
boundary as these types.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from vineyard_nav.core.geometry import Lane
from vineyard_nav.core.nmpc_config import VelocityLimits
from vineyard_nav.core.settings import check_settings, setting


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
    stand_off: float = setting(
        0.7, "Nominal distance across the row from the target's centre to the rover's [m]; "
        "it must exceed half the rover_width plus the safety_margin, and the row corridor "
        "may narrow it (see stop_stand_off).", minimum=0.1, maximum=3.0)
    along_offset: float = setting(
        0.0, "Stop this far past the target's centre along the row [m] (negative: before it), "
        "e.g. to put a tool beside the box.", minimum=-2.0, maximum=2.0)
    stop_side: str = setting(
        "auto", "Side of the target to stop on; auto stays on the rover's side of the lane "
        "centre, so the approach never crosses the target's row.",
        choices=tuple(side.value for side in StopSide))
    rover_length: float = setting(
        0.508, "Footprint length [m] (Jackal 0.508, Husky 0.99): the gap to the target and "
        "which remembered points lie in the rover's path.", minimum=0.1, maximum=3.0)
    rover_width: float = setting(
        0.430, "Footprint width [m] (Jackal 0.43, Husky 0.67): the stand-off keeps the "
        "safety margin from the rover's side, not its centre.", minimum=0.1, maximum=3.0)
    safety_margin: float = setting(
        0.2, "R [m]: the gap the stop pose keeps from the target and from the far row border "
        "(the node passes the robot's R).", minimum=0.0, maximum=2.0)
    # Speed profile and limits.
    maximum_linear_speed: float = setting(
        0.4, "v_max of the approach [m/s] (the node passes the robot's).",
        minimum=0.01, maximum=2.0)
    maximum_angular_speed: float = setting(
        1.0, "omega_max of the approach [rad/s] (the node passes the robot's).",
        minimum=0.01, maximum=4.0)
    acceleration: float = setting(
        0.5, "Speed-up limit of the stop profile [m/s^2].", minimum=0.01, maximum=5.0)
    deceleration: float = setting(
        0.4, "Braking of the stop profile [m/s^2]: the speed follows sqrt(2 a d) down to the "
        "stop.", minimum=0.01, maximum=5.0)
    final_approach_gain: float = setting(
        1.0, "Speed per metre left at the very end [1/s]: the square-root braking alone has "
        "infinite gain at the stop; this linear end stays overdamped with the actuator lag.",
        minimum=0.05, maximum=10.0)
    blind_speed: float = setting(
        0.2, "Speed cap from blind_settle_distance before the target leaves the camera's view "
        "[m/s]: the stop is dead-reckoned from there, and every speed change while blind "
        "moves it by command_delay times the change.", minimum=0.01, maximum=2.0)
    blind_settle_distance: float = setting(
        0.6, "How long before the target leaves the view the rover is already at blind_speed "
        "[m], so detections still correct the stop after the last speed change.",
        minimum=0.0, maximum=5.0)
    command_delay: float = setting(
        0.1, "Dead time from a command to the wheels [s] (supervisor, twist_mux, drive): "
        "dead reckoning follows the command sent that much earlier.",
        minimum=0.0, maximum=1.0)
    creep_speed: float = setting(
        0.04, "Least speed before the stop [m/s], so a rover short of the goal always arrives; "
        "at most maximum_linear_speed.", minimum=0.0, maximum=0.5)
    position_tolerance: float = setting(
        0.02, "The stop is reached within this distance along the goal line [m], less what "
        "the rover still coasts.", minimum=0.001, maximum=0.5)
    # Steering law, per metre travelled: critically damped when heading_gain^2 = 4 lateral_gain.
    lateral_gain: float = setting(
        4.0, "k_y of the goal-line law [1/m^2]: curvature per metre of offset from the goal "
        "line; lateral_gain * maximum_lateral_error must stay below heading_gain.",
        minimum=0.01, maximum=50.0)
    heading_gain: float = setting(
        4.0, "k_psi of the goal-line law [1/m]: curvature per unit sin of the heading error.",
        minimum=0.01, maximum=50.0)
    maximum_lateral_error: float = setting(
        0.5, "The offset the law acts on is clamped to this [m], so a far goal line gives an "
        "approach heading, not a turn toward it.", minimum=0.01, maximum=5.0)
    maximum_curvature: float = setting(
        2.0, "Largest curvature the law commands [1/m].", minimum=0.01, maximum=20.0)
    # Which detections start an approach.
    trigger_distance: float = setting(
        4.0, "A target further than this from base_link [m] does not start an approach yet.",
        minimum=0.5, maximum=20.0)
    minimum_target_x: float = setting(
        1.5, "A target nearer ahead than this [m] is too close to approach smoothly; below "
        "trigger_distance.", minimum=0.0, maximum=20.0)
    maximum_target_lateral: float = setting(
        2.5, "A target further to either side than this [m] is in another row.",
        minimum=0.1, maximum=10.0)
    minimum_confidence: float = setting(
        0.3, "Detections below this confidence are ignored.", minimum=0.0, maximum=1.0)
    confirmations: int = setting(
        2, "Detections of the same target, within association_gate, before an approach "
        "starts: one spurious frame must not stop the rover.", minimum=1, maximum=100)
    association_gate: float = setting(
        0.5, "A detection within this distance of the track (or candidate) is the same "
        "target [m].", minimum=0.01, maximum=5.0)
    # Tracking: the camera's view, detection noise and dead-reckoning drift.
    camera_x: float = setting(
        0.25, "Camera x in base_link [m], the apex of its view.", minimum=-5.0, maximum=5.0)
    view_half_angle_deg: float = setting(
        38.5, "Half the horizontal view used for tracking [deg]: 5 degrees inside the D455's "
        "43.5, so a box at the edge of the image counts as clipped.",
        minimum=1.0, maximum=89.0)
    minimum_view_range: float = setting(
        0.4, "Nearest range the camera measures [m]; below maximum_view_range.",
        minimum=0.0, maximum=5.0)
    maximum_view_range: float = setting(
        6.0, "Farthest range a detection is trusted at [m].", minimum=0.1, maximum=50.0)
    detection_noise: float = setting(
        0.01, "Detection noise [1/m]: a detection's position error is this times its squared "
        "range, so near detections outweigh the far first one in the track.",
        minimum=0.0001, maximum=1.0)
    dead_reckoning_noise: float = setting(
        0.05, "Dead-reckoning drift per square-root metre driven [m/sqrt(m)]: how fast the "
        "track's uncertainty grows while the target is out of view.",
        minimum=0.0, maximum=1.0)
    actuator_time_constant: float = setting(
        0.1, "First-order lag from command to velocity [s]: a rover told to stop rolls on for "
        "about this long, which dead reckoning and the stop account for.",
        minimum=0.0, maximum=2.0)
    lost_timeout: float = setting(
        1.0, "A target whole in view yet undetected for this long [s] is lost.",
        minimum=0.05, maximum=10.0)
    maximum_blind_distance: float = setting(
        3.0, "Distance driven without seeing the target [m] after which dead reckoning is "
        "too uncertain to go on.", minimum=0.1, maximum=20.0)
    lane_heading_gain: float = setting(
        0.2, "Share of the lane's heading blended into the track's row heading each update: "
        "the row lines stay in view when the target does not, a drift-free heading cue.",
        minimum=0.0, maximum=1.0)
    # Holding and the memory of visited targets.
    dwell_time: float = setting(
        3.0, "How long the rover holds beside the target [s] before handing back.",
        minimum=0.0, maximum=600.0)
    visited_radius: float = setting(
        1.0, "A detection within this distance of a served target [m] is that target again "
        "and starts no approach.", minimum=0.05, maximum=10.0)
    visited_forget_distance: float = setting(
        10.0, "A served target is forgotten after the rover has driven this far [m]: dead "
        "reckoning no longer places it.", minimum=0.1, maximum=1000.0)
    # The row corridor and the planner that drives in it.
    goal_lane_half_width: float = setting(
        0.2, "Half width of the lane the planner centres on toward the stop line [m]: "
        "narrower holds the line more tightly in C_lane.", minimum=0.01, maximum=2.0)
    pursuit_distance: float = setting(
        1.5, "The planner's lane joins the stop line this far ahead [m]: the lateral offset "
        "closes over that distance, as pure pursuit does, not within the horizon.",
        minimum=0.1, maximum=10.0)
    corridor_timeout: float = setting(
        0.5, "A row view older than this [s] no longer places the stop pose or lets the "
        "planner drive.", minimum=0.05, maximum=5.0)
    stand_off_gain: float = setting(
        0.3, "Share of the way each new row view moves the stand-off toward the one it "
        "allows: one noisy border must not jerk the stop line.", minimum=0.01, maximum=1.0)
    minimum_target_gap: float = setting(
        0.1, "No lane squeezes the stop pose closer to the target than this gap [m].",
        minimum=0.0, maximum=1.0)
    blocked_timeout: float = setting(
        3.0, "How long the planner may hold the rover still before the approach gives up on "
        "a blocked target [s].", minimum=0.1, maximum=60.0)
    planner_period: float = setting(
        0.1, "Period of the planner's steps [s] (its own time step); its command is held in "
        "between, at most at the profile's speed.", minimum=0.01, maximum=1.0)
    obstacle_memory_distance: float = setting(
        2.0, "An obstacle point in the rover's path is remembered out of view up to this far "
        "ahead [m]: the camera sees nothing closer than about 0.65 m ahead.",
        minimum=0.1, maximum=10.0)

    def validate(self) -> None:
        """Raise ValueError naming the first bad field, so a typo in YAML fails at start-up."""
        check_settings(self)
        if self.stand_off <= 0.5 * self.rover_width + self.safety_margin:
            raise ValueError("stand_off must exceed half the rover_width plus the safety_margin")
        if self.creep_speed > self.maximum_linear_speed:
            raise ValueError("creep_speed must not exceed maximum_linear_speed")
        if self.lateral_gain * self.maximum_lateral_error >= self.heading_gain:
            # Otherwise no approach heading balances the lateral term and the rover circles.
            raise ValueError("lateral_gain * maximum_lateral_error must be below heading_gain")
        if self.maximum_view_range <= self.minimum_view_range:
            raise ValueError("maximum_view_range must exceed minimum_view_range")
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
