"""2D collision geometry of the world: circles and oriented boxes tested against a footprint.

The rover only touches things at ground level, so a plan-view test of the oriented footprint
rectangle is enough; shapes are stored as arrays so a check is a handful of vector operations
even with hundreds of trunks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Shape:
    """Description of one collidable object, returned when the rover hits it."""

    object_id: str
    kind: str


@dataclass(frozen=True, eq=False)
class CollisionShapes:
    """Circles (centre, radius) and oriented boxes (centre, half extents, yaw)."""

    circle_centres: np.ndarray
    circle_radii: np.ndarray
    circle_shapes: tuple[Shape, ...]
    box_centres: np.ndarray
    box_half_extents: np.ndarray
    box_yaws: np.ndarray
    box_shapes: tuple[Shape, ...]

    @classmethod
    def build(
        cls,
        circles: list[tuple[float, float, float, Shape]],
        boxes: list[tuple[float, float, float, float, float, Shape]],
    ) -> CollisionShapes:
        """circles: (x, y, radius, shape); boxes: (x, y, half_length, half_width, yaw, shape)."""
        circle_array = np.array([c[:3] for c in circles], float).reshape(-1, 3)
        box_array = np.array([b[:5] for b in boxes], float).reshape(-1, 5)
        return cls(
            circle_array[:, :2],
            circle_array[:, 2],
            tuple(c[3] for c in circles),
            box_array[:, :2],
            box_array[:, 2:4],
            box_array[:, 4],
            tuple(b[5] for b in boxes),
        )

    def __len__(self) -> int:
        return len(self.circle_shapes) + len(self.box_shapes)

    def hits(
        self, x: float, y: float, yaw: float, half_length: float, half_width: float
    ) -> list[Shape]:
        """Shapes overlapping the footprint rectangle centred at (x, y) with heading yaw.

        A bounding-circle pass first keeps the exact tests to the few shapes nearby; the rover
        calls this every 10 ms of simulated time.
        """
        reach = float(np.hypot(half_length, half_width))
        cos_yaw, sin_yaw = np.cos(yaw), np.sin(yaw)
        hit: list[Shape] = []
        if len(self.circle_radii):
            relative = self.circle_centres - (x, y)
            near = np.flatnonzero(
                np.einsum("ij,ij->i", relative, relative) <= (reach + self.circle_radii) ** 2
            )
            relative = relative[near]
            local_x = relative[:, 0] * cos_yaw + relative[:, 1] * sin_yaw
            local_y = -relative[:, 0] * sin_yaw + relative[:, 1] * cos_yaw
            nearest_x = np.clip(local_x, -half_length, half_length)
            nearest_y = np.clip(local_y, -half_width, half_width)
            distance_squared = (local_x - nearest_x) ** 2 + (local_y - nearest_y) ** 2
            touching = near[distance_squared <= self.circle_radii[near] ** 2]
            hit += [self.circle_shapes[i] for i in touching]
        if len(self.box_yaws):
            relative = self.box_centres - (x, y)
            box_reach = np.hypot(self.box_half_extents[:, 0], self.box_half_extents[:, 1])
            near = np.flatnonzero(
                np.einsum("ij,ij->i", relative, relative) <= (reach + box_reach) ** 2
            )
            if len(near):
                overlap = _boxes_overlap(
                    np.array([x, y]), np.array([half_length, half_width]), yaw,
                    self.box_centres[near], self.box_half_extents[near], self.box_yaws[near],
                )
                hit += [self.box_shapes[i] for i in near[overlap]]
        return hit


def _boxes_overlap(
    centre: np.ndarray,
    half: np.ndarray,
    yaw: float,
    centres: np.ndarray,
    halves: np.ndarray,
    yaws: np.ndarray,
) -> np.ndarray:
    """Separating-axis test of one oriented rectangle against many, in closed form: with
    delta the relative yaw, each box's projected half width on the other's axes is
    h0 |cos delta| + h1 |sin delta| (or swapped), so no axis vectors are formed."""
    dx, dy = centres[:, 0] - centre[0], centres[:, 1] - centre[1]
    cos_own, sin_own = np.cos(yaw), np.sin(yaw)
    cos_other, sin_other = np.cos(yaws), np.sin(yaws)
    cos_delta = np.abs(np.cos(yaws - yaw))
    sin_delta = np.abs(np.sin(yaws - yaw))
    h0, h1 = half
    other0, other1 = halves[:, 0], halves[:, 1]
    own_along = np.abs(dx * cos_own + dy * sin_own)
    own_across = np.abs(-dx * sin_own + dy * cos_own)
    other_along = np.abs(dx * cos_other + dy * sin_other)
    other_across = np.abs(-dx * sin_other + dy * cos_other)
    separated = own_along > h0 + other0 * cos_delta + other1 * sin_delta
    separated |= own_across > h1 + other0 * sin_delta + other1 * cos_delta
    separated |= other_along > other0 + h0 * cos_delta + h1 * sin_delta
    separated |= other_across > other1 + h0 * sin_delta + h1 * cos_delta
    return ~separated
