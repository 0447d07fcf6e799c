"""Whether the obstacle points ahead leave the rover a passage inside the row, and if not,
where the NMPC must stop.

The NMPC's keep-in constraint is soft (an exact penalty, so that a rover brushing a border can
leave it), and its obstacle constraint is hard. A cluster that leaves less room than the
rover needs beside it is then "passed" by a plan that leaves the row: at 1.0 m/s a worker
stepping into a 1.5 m lane drew a swerve into the canopy, where the collision guard held the
rover until the time limit, instead of a stop in front of the worker.

In the NMPC's own geometry the footprint centre keeps R (safety_margin) inside each raw row
border and rho (obstacle_radius, which covers half the body and its margin) from every point.
So a disk of radius rho around each point is forbidden to the centre, as is the band within R
of either border. The lane is blocked exactly when a chain of those disks, each within 2 rho
of the next, reaches from the left band to the right one: no path of the centre crosses such
a chain (the rover needs R + rho between a point and a border, and 2 rho between two points).
A blocked lane gets a line of points across the row in front of the chain, so the optimum
is to drive up to it and stop, not to swerve past.

The test is judged in the lane's frame (along the middle line and across it), not along the
rover's heading: a rover turned on the spot at a ragged row end still has the same chain
ahead of it and the same stop line across the lane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.core.nmpc_config import NmpcConfig

# Status prefix of a step whose lane is blocked by obstacles.
NO_PASSAGE = "no passage"
# Points closer than this share of rho to a point already kept add nothing to the chain test
# (a voxel column's heights, a face's neighbouring voxels) and are skipped before the
# pairwise distances.
REPRESENTATIVE_SHARE = 0.25
# Spacing of the stop line's points as a share of rho: the obstacle selection's spacing
# (nmpc_obstacles.SELECTION_SPACING_SHARE), so that the constrained ones bound the whole line.
WALL_SPACING_SHARE = 1.0 / 6.0
# How far short of touching the stop line [m] the NMPC's travel target ends: the plan comes
# to rest there instead of pressing its last state onto the stop line's constraints.
STOP_SHORT = 0.1


@dataclass(frozen=True, slots=True)
class Passage:
    """The chain test's answer for one step's points and row borders."""

    blocked: bool
    depth: float = math.inf  # x [m] of the nearest point of the blocking chain inside the row
    room: float = math.inf  # widest gap beside that chain to a raw border [m]
    needed: float = 0.0  # R + rho [m]
    wall: np.ndarray | None = None  # (W, 2) stop-line points in front of the chain
    chain: np.ndarray | None = None  # (C, 2) the blocking chain's representative points
    target: float = math.inf  # travel along the lane [m] the plan stops at (inf: none)

    def status(self) -> str:
        return (f"{NO_PASSAGE}: obstacle at {self.depth:.2f} m leaves {self.room:.2f} m of "
                f"the lane, the rover needs {self.needed:.2f} m")


@dataclass(frozen=True, slots=True)
class LaneFrame:
    """The lane's own axes in the rover frame: `along` the middle line of the raw borders
    from the rover's foot on it (`origin`), `across` to the left of it."""

    origin: np.ndarray  # (2,)
    along: np.ndarray  # (2,) unit
    across: np.ndarray  # (2,) unit

    @classmethod
    def of(cls, borders: Lane) -> LaneFrame:
        middle = borders.middle
        norm = math.hypot(1.0, middle.slope)
        along = np.array([1.0, middle.slope]) / norm
        across = np.array([-middle.slope, 1.0]) / norm
        # The foot of the perpendicular from the rover (the origin) onto the middle line.
        return cls(across * (middle.intercept / norm), along, across)

    def to_lane(self, points: np.ndarray) -> np.ndarray:
        """(M, 2) rover-frame points as (along, across) coordinates."""
        shifted = np.asarray(points, dtype=float).reshape(-1, 2) - self.origin
        return np.column_stack((shifted @ self.along, shifted @ self.across))

    def to_rover(self, lane_points: np.ndarray) -> np.ndarray:
        """(M, 2) (along, across) coordinates as rover-frame points."""
        lane_points = np.asarray(lane_points, dtype=float).reshape(-1, 2)
        return (self.origin + lane_points[:, :1] * self.along
                + lane_points[:, 1:2] * self.across)


def border_clearance(line: Line, bend: float, points: np.ndarray, left: bool) -> np.ndarray:
    """Perpendicular distance of each point inside the (bent) border line (>= 0: inside)."""
    x, y = points[:, 0], points[:, 1]
    offset = line.slope * x + line.intercept + bend * x * x - y
    return (offset if left else -offset) / np.hypot(1.0, line.slope + 2.0 * bend * x)


def representatives(points: np.ndarray, cell: float) -> np.ndarray:
    """One point per square cell of side `cell`, in the given order.

    Representatives are real points, so two of them closer than 2 rho are a true link and
    one within R + rho of a border truly reaches its band: the reduction can miss a chain
    (erring toward the plain NMPC), never invent one.
    """
    if not len(points):
        return points
    _, first = np.unique(np.floor(points / cell).astype(np.int64), axis=0, return_index=True)
    return points[np.sort(first)]


def components(points: np.ndarray, reach: float) -> np.ndarray:
    """Label per point: points closer than `reach`, directly or through others, share one."""
    difference = points[:, None, :] - points[None, :, :]
    linked = np.einsum("ijk,ijk->ij", difference, difference) < reach * reach
    labels = np.arange(len(points))
    while True:  # the smallest label spreads a link further, then jumps along its labels
        spread = np.where(linked, labels[None, :], len(points)).min(axis=1)
        spread = spread[spread]
        if np.array_equal(spread, labels):
            return labels
        labels = spread


def find_passage(config: NmpcConfig, points: np.ndarray, row_borders: Lane | None,
                 bend: float = 0.0) -> Passage:
    """Whether the points ahead of the footprint leave the rover a way between the borders.

    points: (M, 2) in the rover frame; row_borders: the raw borders the keep-in constraint
    holds R inside, or None (no borders: nothing closes the lane).
    """
    margin, radius = config.safety_margin, config.obstacle_radius
    needed = margin + radius
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if row_borders is None or not len(points):
        return Passage(False, needed=needed)
    # A chain beside or behind the footprint (along the lane) is one the rover is already
    # in or past.
    frame = LaneFrame.of(row_borders)
    ahead = points[frame.to_lane(points)[:, 0] > max(config.circle_offsets)]
    left = border_clearance(row_borders.left, bend, ahead, True)
    right = border_clearance(row_borders.right, bend, ahead, False)
    # A point more than rho outside a border links only points that reach that border's
    # band themselves: it adds no chain across the lane.
    keep = (left > -radius) & (right > -radius)
    ahead = representatives(ahead[keep], REPRESENTATIVE_SHARE * radius)
    if not len(ahead):
        return Passage(False, needed=needed)
    left = border_clearance(row_borders.left, bend, ahead, True)
    right = border_clearance(row_borders.right, bend, ahead, False)
    labels = components(ahead, 2.0 * radius)
    touches_left = np.zeros(len(ahead), dtype=bool)
    touches_right = np.zeros(len(ahead), dtype=bool)
    np.logical_or.at(touches_left, labels, left < needed)
    np.logical_or.at(touches_right, labels, right < needed)
    blocking = touches_left[labels] & touches_right[labels]
    if not np.any(blocking):
        return Passage(False, needed=needed)
    # The chains' points the centre itself could reach (canopy leaves near a border belong
    # to a chain but do not tell where the rover must stop); the nearest chain counts.
    inside = blocking & (left >= margin) & (right >= margin)
    chosen = inside if np.any(inside) else blocking
    along = frame.to_lane(ahead)[:, 0]
    nearest = int(np.flatnonzero(chosen)[np.argmin(along[chosen])])
    chain = chosen & (labels == labels[nearest])
    depth = float(along[nearest])
    room = float(max(left[chain].min(), right[chain].min(), 0.0))
    wall = stop_line(row_borders, bend, frame, depth, radius)
    target = max(depth - radius - max(config.circle_offsets) - STOP_SHORT, 0.0)
    return Passage(True, depth, room, needed, wall,
                   ahead[blocking & (labels == labels[nearest])], target)


def stop_line(borders: Lane, bend: float, frame: LaneFrame, depth: float,
              radius: float) -> np.ndarray:
    """(W, 2) points across the lane `depth` metres along it, from one raw border to the
    other: passing them needs the centre rho outside a border, which the keep-in penalty
    never pays for."""
    foot = frame.to_rover(np.array([[depth, 0.0]]))
    left = float(border_clearance(borders.left, bend, foot, True)[0])
    right = float(border_clearance(borders.right, bend, foot, False)[0])
    spacing = WALL_SPACING_SHARE * radius
    count = max(2, math.ceil(abs(left + right) / spacing) + 1)
    lateral = np.linspace(-right, left, count)
    return foot + lateral[:, None] * frame.across
