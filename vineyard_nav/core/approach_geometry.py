"""Where the approach stops and what it sees, in the current rover frame.

The stop pose is chosen in the row corridor: the nominal stand-off when it keeps the safety
margin to both the target and the far row border, else the nearest stand-off that does, else
(a lane too narrow for both margins) the pose with equal gaps to the target and the border.
The camera's view decides when a detection can correct the track, when the target has left
the view, and which remembered obstacle points are out of view in the rover's path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vineyard_nav.core.approach_config import RowCorridor, StopPose, TargetApproachConfig
from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.core.lane_tracking import lane_in_frame
from vineyard_nav.core.pose import Pose, clamp, to_frame, wrap_angle

# Obstacle points this close outside the target's box are the target (detection noise).
TARGET_GROWTH = 0.1


@dataclass(slots=True)
class TargetTrack:
    """The target being approached, in the current rover frame."""

    x: float
    y: float
    width: float
    length: float
    variance: float
    last_seen: float
    row_heading: float
    side: float  # +1: the rover stops on the target's left (larger y), -1 on its right
    stand_off: float
    stop_pose: StopPose = StopPose.NOMINAL
    blind_distance: float = 0.0
    stalled_since: float | None = None


class GoalErrors(NamedTuple):
    """The rover relative to the goal line: distance left along it, offset from it (+ left)
    and heading relative to it."""

    along: float
    lateral: float
    heading: float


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


def far_gap(track: TargetTrack, borders: Lane | None) -> float | None:
    """Distance from the target's centre to the row border on the rover's side of it,
    or None when no border is known there (no view, or a border on the wrong side)."""
    if borders is None:
        return None
    far = borders.left if track.side > 0.0 else borders.right
    gap = -track.side * far.signed_distance(track.x, track.y)
    return gap if gap > 0.0 else None


def stop_goal(track: TargetTrack, along_offset: float) -> Pose:
    """Stop pose beside the target: along the row by along_offset, across it by the
    stand-off chosen in the row corridor (see stop_stand_off)."""
    heading = track.row_heading
    cosine, sine = math.cos(heading), math.sin(heading)
    lateral = track.side * track.stand_off
    return (track.x + cosine * along_offset - sine * lateral,
            track.y + sine * along_offset + cosine * lateral,
            heading)


def goal_errors(goal: Pose) -> GoalErrors:
    goal_x, goal_y, heading = goal
    cosine, sine = math.cos(heading), math.sin(heading)
    along = goal_x * cosine + goal_y * sine
    lateral = goal_x * sine - goal_y * cosine
    return GoalErrors(along, lateral, wrap_angle(-heading))


def footprint_gap(track: TargetTrack, rover_length: float, rover_width: float) -> float:
    """Gap between the rover footprint and the target's box (both axis-aligned here)."""
    gap_x = abs(track.x) - 0.5 * (rover_length + track.length)
    gap_y = abs(track.y) - 0.5 * (rover_width + track.width)
    return math.hypot(max(gap_x, 0.0), max(gap_y, 0.0)) if max(gap_x, gap_y) > 0 else 0.0


# ------------------------------------------------------------------- camera view
@dataclass(frozen=True, slots=True)
class CameraView:
    """The camera's horizontal view in the rover frame: a range band and a half angle."""

    camera_x: float
    minimum_range: float
    maximum_range: float
    half_angle: float  # [rad]

    @classmethod
    def of(cls, config: TargetApproachConfig) -> CameraView:
        return cls(config.camera_x, config.minimum_view_range, config.maximum_view_range,
                   math.radians(config.view_half_angle_deg))

    def contains(self, x: float, y: float) -> bool:
        forward = x - self.camera_x
        distance, bearing = math.hypot(forward, y), abs(math.atan2(y, forward))
        return (self.minimum_range <= distance <= self.maximum_range
                and bearing <= self.half_angle)

    def contains_points(self, points: np.ndarray) -> np.ndarray:
        """Mask of the (M, 2) points in view."""
        forward = points[:, 0] - self.camera_x
        distance = np.hypot(forward, points[:, 1])
        return ((distance >= self.minimum_range) & (distance <= self.maximum_range)
                & (np.abs(np.arctan2(points[:, 1], forward)) <= self.half_angle))

    def sees_whole(self, track: TargetTrack) -> bool:
        """Every footprint corner is in view: a clipped box would bias the measured centre."""
        half_length, half_width = 0.5 * track.length, 0.5 * track.width
        return all(self.contains(track.x + sx * half_length, track.y + sy * half_width)
                   for sx in (-1.0, 1.0) for sy in (-1.0, 1.0))

    def leaves_view_at(self, track: TargetTrack, along_offset: float) -> float:
        """Distance to the stop at which the target's far outer corner leaves the field of
        view, for a rover on the stop line heading along the row."""
        lateral = track.stand_off + 0.5 * track.width
        return (self.camera_x + 0.5 * track.length - along_offset
                + lateral / math.tan(self.half_angle))


# ------------------------------------------------------------------- row corridor
def usable_corridor(corridor: RowCorridor | None) -> RowCorridor | None:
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


def corridor_in_frame(corridor: RowCorridor, motion: Pose) -> RowCorridor:
    borders = lane_in_frame(corridor.borders, motion) if corridor.borders is not None else None
    points = to_frame(corridor.obstacles, motion) if len(corridor.obstacles) else (
        corridor.obstacles)
    return RowCorridor(borders, points)


def blind_in_path(points: np.ndarray, view: CameraView, config: TargetApproachConfig
                  ) -> np.ndarray:
    """Mask of points out of the camera's view, ahead of the footprint, within its width
    and within the horizon the planner can reach."""
    if not len(points):
        return np.zeros(0, dtype=bool)
    ahead = (points[:, 0] > 0.5 * config.rover_length) & (
        points[:, 0] <= config.obstacle_memory_distance)
    in_path = np.abs(points[:, 1]) < 0.5 * config.rover_width
    return ~view.contains_points(points) & ahead & in_path


def inside_target(points: np.ndarray, track: TargetTrack) -> np.ndarray:
    """Mask of the points that belong to the target: inside its footprint, grown a little."""
    if not len(points):
        return np.zeros(0, dtype=bool)
    cosine, sine = math.cos(track.row_heading), math.sin(track.row_heading)
    dx, dy = points[:, 0] - track.x, points[:, 1] - track.y
    along = np.abs(cosine * dx + sine * dy)
    across = np.abs(-sine * dx + cosine * dy)
    return (along <= 0.5 * track.length + TARGET_GROWTH) & (
        across <= 0.5 * track.width + TARGET_GROWTH)


def pursuit_lane(goal: Pose, along: float, pursuit_distance: float, half_width: float) -> Lane:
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
