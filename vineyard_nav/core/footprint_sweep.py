"""The rover's footprint swept along a command: where it first touches an obstacle point.

A constant command (v, omega) moves base_link along a circular arc; the footprint rectangle
is placed along it every few centimetres and tested against the points. The collision guard
asks this for the distance it may still drive before the stop margin.
"""

from __future__ import annotations

import math

import numpy as np

from vineyard_nav.core.collision_guard_config import CollisionGuardConfig


def arc_poses(linear: float, angular: float, distance: float, step: float) -> np.ndarray:
    """(S, 3) poses of base_link along the constant command's arc, every `step` metres."""
    count = max(1, math.ceil(distance / step))
    s = np.linspace(0.0, distance, count + 1) * math.copysign(1.0, linear)
    curvature = angular / linear
    theta = curvature * s
    if abs(curvature) < 1e-6:
        x, y = s, 0.5 * curvature * s * s
    else:
        x, y = np.sin(theta) / curvature, (1.0 - np.cos(theta)) / curvature
    return np.column_stack([x, y, theta])


def _inside_footprint(points: np.ndarray, poses: np.ndarray, config: CollisionGuardConfig,
                      front_margin: float, side_margin: float) -> np.ndarray:
    """(S, M): whether each point lies in the expanded footprint at each pose."""
    dx = points[None, :, 0] - poses[:, 0:1]
    dy = points[None, :, 1] - poses[:, 1:2]
    cosine, sine = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    forward = cosine * dx + sine * dy
    left = -sine * dx + cosine * dy
    return ((forward <= config.footprint_front + front_margin)
            & (forward >= config.footprint_rear - front_margin)
            & (np.abs(left) <= 0.5 * config.rover_width + side_margin))


def first_contact(points: np.ndarray, linear: float, angular: float, reach: float,
                  config: CollisionGuardConfig) -> float:
    """Distance along the arc [m] at which the footprint (with the side margin) first
    touches a point; inf when it does not within `reach`."""
    if not len(points):
        return math.inf
    radius = reach + math.hypot(max(abs(config.footprint_front), abs(config.footprint_rear)),
                                0.5 * config.rover_width) + config.side_margin
    points = points[np.hypot(points[:, 0], points[:, 1]) <= radius]
    if not len(points):
        return math.inf
    step = 0.5 * config.voxel_size
    poses = arc_poses(linear, angular, reach, step)
    inside = _inside_footprint(points, poses, config, 0.0, config.side_margin).any(axis=1)
    hits = np.flatnonzero(inside)
    if not len(hits):
        return math.inf
    return float(hits[0]) * reach / (len(poses) - 1)


def contact_turning(points: np.ndarray, sweep: float, config: CollisionGuardConfig) -> bool:
    """Whether the footprint (with the stop margin) touches a point while turning on the
    spot through `sweep` radians."""
    if not len(points):
        return False
    angles = np.linspace(0.0, sweep, max(2, math.ceil(abs(sweep) / math.radians(2.0)) + 1))
    poses = np.column_stack([np.zeros_like(angles), np.zeros_like(angles), angles])
    return bool(_inside_footprint(points, poses, config, config.stop_margin,
                                  config.stop_margin).any())
