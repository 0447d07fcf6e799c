"""Ground-truth geometry for the evaluation: offsets, heading errors and clearances.

Clearance is the plan-view distance between the rover's footprint rectangle and the nearest
collision shape (trunk, canopy, post, obstacle, target), the quantity a collision check
thresholds at zero.
"""

from __future__ import annotations

import numpy as np

from vineyard_nav.sim.collision import CollisionShapes


class ClearanceField:
    """Footprint-to-world distances; oriented boxes are sampled on their outline once."""

    def __init__(self, shapes: CollisionShapes, spacing: float = 0.03) -> None:
        self.circle_centres = np.asarray(shapes.circle_centres, float).reshape(-1, 2)
        self.circle_radii = np.asarray(shapes.circle_radii, float).reshape(-1)
        outlines = [self._outline(centre, half, yaw, spacing) for centre, half, yaw in zip(
            shapes.box_centres, shapes.box_half_extents, shapes.box_yaws, strict=True)]
        self.outline_points = np.concatenate(outlines) if outlines else np.zeros((0, 2))

    @staticmethod
    def _outline(centre, half, yaw, spacing) -> np.ndarray:
        length, width = 2 * half[0], 2 * half[1]
        along = np.linspace(-half[0], half[0], max(int(length / spacing), 2))
        across = np.linspace(-half[1], half[1], max(int(width / spacing), 2))
        local = np.concatenate([
            np.stack([along, np.full_like(along, half[1])], 1),
            np.stack([along, np.full_like(along, -half[1])], 1),
            np.stack([np.full_like(across, half[0]), across], 1),
            np.stack([np.full_like(across, -half[0]), across], 1),
        ])
        rotation = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        return local @ rotation.T + centre

    def clearance(self, x: float, y: float, yaw: float, half_length: float,
                  half_width: float) -> float:
        """Distance from the footprint to the nearest shape (0 when touching)."""
        best = np.inf
        if len(self.circle_radii):
            best = min(best, float(np.min(
                _rectangle_distance(self.circle_centres, x, y, yaw, half_length, half_width)
                - self.circle_radii)))
        if len(self.outline_points):
            best = min(best, float(np.min(_rectangle_distance(
                self.outline_points, x, y, yaw, half_length, half_width))))
        return max(best, 0.0)


def _rectangle_distance(points, x, y, yaw, half_length, half_width) -> np.ndarray:
    relative = points - (x, y)
    cos_yaw, sin_yaw = np.cos(yaw), np.sin(yaw)
    local_x = relative[:, 0] * cos_yaw + relative[:, 1] * sin_yaw
    local_y = -relative[:, 0] * sin_yaw + relative[:, 1] * cos_yaw
    outside_x = np.maximum(np.abs(local_x) - half_length, 0.0)
    outside_y = np.maximum(np.abs(local_y) - half_width, 0.0)
    return np.hypot(outside_x, outside_y)
