"""Shared geometric vocabulary of the row: border lines, lanes, lane modes, statuses.

Everything is expressed in the rover frame (base_link: x forward, y left, z up), the only frame a
position-agnostic controller ever needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class LaneMode(StrEnum):
    """Which part of the row the rover drives in (the paper's optional half-row lane)."""

    CENTRE = "centre"
    LEFT = "left"
    RIGHT = "right"


class RowStatus(StrEnum):
    """Outcome of one row fit; only OK and ONE_SIDE_MISSING carry a usable lane."""

    OK = "ok"
    ONE_SIDE_MISSING = "one_side_missing"
    EMPTY_VIEW = "empty_view"
    NO_ROW = "no_row"
    NEAR_PERPENDICULAR = "near_perpendicular"
    INVALID_INPUT = "invalid_input"
    # The sensor cannot see (covered, blanked, or something nearer than its minimum range
    # fills the view): a fault that stops the rover, unlike an empty view at a row end.
    BLIND = "blind"

    @property
    def has_lane(self) -> bool:
        return self in (RowStatus.OK, RowStatus.ONE_SIDE_MISSING)


@dataclass(frozen=True, slots=True)
class Line:
    """A border line y = slope * x + intercept in the rover frame."""

    slope: float
    intercept: float

    def y_at(self, x: float | np.ndarray) -> float | np.ndarray:
        return self.slope * x + self.intercept

    @property
    def angle(self) -> float:
        """Angle of the line to the rover's x axis, in radians, within (-pi/2, pi/2)."""
        return math.atan(self.slope)

    def shifted(self, lateral: float) -> Line:
        """The parallel line moved by a perpendicular distance (positive toward +y)."""
        return Line(self.slope, self.intercept + lateral * math.hypot(1.0, self.slope))

    def signed_distance(self, x: float | np.ndarray, y: float | np.ndarray):
        """Perpendicular distance of points to the line, positive on the +y (left) side."""
        return (y - self.slope * x - self.intercept) / math.hypot(1.0, self.slope)

    def is_finite(self) -> bool:
        return math.isfinite(self.slope) and math.isfinite(self.intercept)


def middle_line(left: Line, right: Line) -> Line:
    """The paper's middle line: the average of the two border lines' coefficients."""
    return Line(0.5 * (left.slope + right.slope), 0.5 * (left.intercept + right.intercept))


@dataclass(frozen=True, slots=True)
class Lane:
    """The two lines that bound where the rover should drive (left has the larger y)."""

    left: Line
    right: Line

    @property
    def middle(self) -> Line:
        return middle_line(self.left, self.right)

    def width_at(self, x: float) -> float:
        return float(self.left.y_at(x) - self.right.y_at(x))

    def is_finite(self) -> bool:
        return self.left.is_finite() and self.right.is_finite()


def lane_for_mode(left_border: Line, right_border: Line, mode: LaneMode) -> Lane:
    """The lane between the borders (centre) or between the middle line and one border."""
    middle = middle_line(left_border, right_border)
    if mode is LaneMode.LEFT:
        return Lane(left_border, middle)
    if mode is LaneMode.RIGHT:
        return Lane(middle, right_border)
    return Lane(left_border, right_border)


def apply_safety_margin(lane: Lane, margin: float, minimum_width: float = 0.1) -> Lane:
    """Move each lane line inward by the safety margin R (perpendicular distance).

    A lane narrower than 2 R + minimum_width collapses to minimum_width around its middle line
    rather than inverting, so the lane-centrality cost stays well defined in narrow rows.
    """
    left = lane.left.shifted(-margin)
    right = lane.right.shifted(margin)
    if left.y_at(0.0) - right.y_at(0.0) >= minimum_width:
        return Lane(left, right)
    middle = lane.middle
    return Lane(middle.shifted(0.5 * minimum_width), middle.shifted(-0.5 * minimum_width))
