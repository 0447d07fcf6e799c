"""A ROS-free closed loop for the controllers: a unicycle in a corridor of two plant rows.

Each step the row border lines are recomputed from the true pose, as the camera pipeline
would report them in the rover frame: exact lines for a straight row, least-squares lines
through the border points ahead for a curved row (the same straight-line model error the real
fitter makes on a curve).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vineyard_nav.core.geometry import Lane, LaneMode, Line, apply_safety_margin, lane_for_mode
from vineyard_nav.core.nmpc_config import NmpcResult, VelocityLimits
from vineyard_nav.core.nmpc_controller import NmpcController

Pose = tuple[float, float, float]
# Depth range over which the simulated fitter sees the borders (metres ahead).
VIEW = (0.5, 4.0)
# The brief's start: 0.3 m off the lane centre, 10 degrees off the row.
OFFSET_START: Pose = (0.0, 0.3, math.radians(10.0))


def wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def world_to_rover(points: np.ndarray, pose: Pose) -> np.ndarray:
    x, y, theta = pose
    cosine, sine = math.cos(theta), math.sin(theta)
    shifted = np.asarray(points, dtype=float).reshape(-1, 2) - (x, y)
    forward = cosine * shifted[:, 0] + sine * shifted[:, 1]
    left = -sine * shifted[:, 0] + cosine * shifted[:, 1]
    return np.column_stack((forward, left))


def fit_line(points: np.ndarray) -> Line:
    slope, intercept = np.polyfit(points[:, 0], points[:, 1], 1)
    return Line(float(slope), float(intercept))


@dataclass(frozen=True)
class StraightCorridor:
    """Rows along the world x axis, centre line y = 0."""

    width: float = 1.8

    def borders(self, pose: Pose) -> Lane:
        half = 0.5 * self.width
        left = world_to_rover(np.array([[0.0, half], [1.0, half]]), pose)
        right = world_to_rover(np.array([[0.0, -half], [1.0, -half]]), pose)
        return Lane(fit_line(left), fit_line(right))

    def lateral(self, pose: Pose) -> float:
        """Signed distance of the rover from the row centre line, positive to the left."""
        return pose[1]

    def heading_error(self, pose: Pose) -> float:
        return wrap(pose[2])


@dataclass(frozen=True)
class ArcCorridor:
    """Rows bending left on a circle of `radius` about (0, radius); starts heading along x."""

    radius: float = 20.0
    width: float = 1.8

    def _angle(self, pose: Pose) -> float:
        return math.atan2(pose[1] - self.radius, pose[0])

    def borders(self, pose: Pose) -> Lane:
        start = self._angle(pose)
        lines = []
        for border_radius in (self.radius - 0.5 * self.width, self.radius + 0.5 * self.width):
            arc = np.linspace(*VIEW, 12) / border_radius + start
            points = np.column_stack(
                (border_radius * np.cos(arc), self.radius + border_radius * np.sin(arc))
            )
            lines.append(fit_line(world_to_rover(points, pose)))
        return Lane(*lines)

    def lateral(self, pose: Pose) -> float:
        return self.radius - math.hypot(pose[0], pose[1] - self.radius)

    def heading_error(self, pose: Pose) -> float:
        return wrap(pose[2] - (self._angle(pose) + 0.5 * math.pi))


def move(pose: Pose, linear: float, angular: float, duration: float, substeps: int = 10) -> Pose:
    """Integrate the unicycle with midpoint substeps (independent of the controller's RK4)."""
    x, y, theta = pose
    step = duration / substeps
    for _ in range(substeps):
        middle = theta + 0.5 * angular * step
        x += linear * step * math.cos(middle)
        y += linear * step * math.sin(middle)
        theta += angular * step
    return x, y, theta


@dataclass
class Trace:
    poses: list[Pose] = field(default_factory=list)
    commands: list[tuple[float, float]] = field(default_factory=list)
    results: list[NmpcResult] = field(default_factory=list)
    laterals: list[float] = field(default_factory=list)
    heading_errors: list[float] = field(default_factory=list)

    def positions(self) -> np.ndarray:
        return np.array([pose[:2] for pose in self.poses])


def run(
    controller: NmpcController,
    corridor,
    steps: int,
    start: Pose = OFFSET_START,
    mode: LaneMode = LaneMode.CENTRE,
    obstacles: np.ndarray | None = None,
    limits: VelocityLimits | None = None,
    time_step: float = 0.1,
    jitter: float = 0.0,
) -> Trace:
    """Close the loop for `steps` control periods; the command is held for one period.

    jitter: each period is time_step * (1 + uniform(-jitter, jitter)), as with a loaded
    computer; the controller is told the true elapsed time.
    """
    periods = time_step * (1.0 + np.random.default_rng(1).uniform(-jitter, jitter, steps))
    trace = Trace()
    pose = start
    elapsed = time_step
    margin = controller.config.safety_margin
    world_points = np.zeros((0, 2)) if obstacles is None else np.asarray(obstacles, float)
    for period in periods:
        trace.poses.append(pose)
        trace.laterals.append(corridor.lateral(pose))
        trace.heading_errors.append(corridor.heading_error(pose))
        borders = corridor.borders(pose)
        lane = apply_safety_margin(lane_for_mode(borders.left, borders.right, mode), margin)
        result = controller.step(
            lane, borders, world_to_rover(world_points, pose), elapsed=elapsed, limits=limits
        )
        trace.results.append(result)
        trace.commands.append(result.command)
        pose = move(pose, *result.command, period)
        elapsed = period
    trace.poses.append(pose)
    trace.laterals.append(corridor.lateral(pose))
    trace.heading_errors.append(corridor.heading_error(pose))
    return trace


def obstacle_clearance(trace: Trace, obstacles: np.ndarray) -> float:
    """Smallest distance between any visited pose and any obstacle point (world frame)."""
    positions = trace.positions()
    difference = positions[:, None, :] - np.asarray(obstacles)[None, :, :]
    return float(np.sqrt(np.einsum("ijk,ijk->ij", difference, difference)).min())
