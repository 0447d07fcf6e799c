"""Free space from the rays of a frame: a remembered obstacle the sensor now sees through.

An obstacle close to a D455 (nearer than its 0.4 m minimum range) gives no points at all, so
it is remembered from the frames that saw it. The same silence follows when it has gone (a
worker steps back out of the lane): the remembered points can only be cleared by evidence,
and the evidence is the rays through where they were. If the rays in that direction now
return from farther away, the space in front of those returns is empty and the remembered
point is gone; if they return nothing (still blocked, too near) it stays.

Some remembered points lie where no ray goes at all (the face of a crate right at the bumper
is below a level camera's view). They belong to an object whose other points the rays can
test, so objects are cleared whole: a cluster most of whose testable points are seen
through has gone, its unseen points with it.
"""

from __future__ import annotations

import math

import numpy as np

# Directions are binned on a sphere about the sensor; one bin spans this many degrees.
BIN_DEGREES = 0.75
_AZIMUTH_BINS = round(360.0 / BIN_DEGREES)
_ELEVATION_BINS = round(180.0 / BIN_DEGREES) + 1


def direction_bins(points_sensor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(bin index, range) of (N, 3) points in a sensor body frame (x forward, z up)."""
    points = np.asarray(points_sensor, dtype=np.float64).reshape(-1, 3)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    horizontal = np.hypot(x, y)
    distance = np.hypot(horizontal, z)
    azimuth = np.degrees(np.arctan2(y, x)) + 180.0
    elevation = np.degrees(np.arctan2(z, horizontal)) + 90.0
    column = np.minimum((azimuth / BIN_DEGREES).astype(np.int64), _AZIMUTH_BINS - 1)
    row = np.minimum((elevation / BIN_DEGREES).astype(np.int64), _ELEVATION_BINS - 1)
    return row * _AZIMUTH_BINS + column, distance


def seen_through(remembered_sensor: np.ndarray, frame_sensor: np.ndarray,
                 tolerance: float = 0.05, relative_tolerance: float = 0.03,
                 density_fraction: float = 0.5) -> np.ndarray:
    """Which remembered points (K, 3) the frame's valid points (N, 3) see past.

    Both in the same sensor body frame. A remembered point is seen through when its
    direction bin holds returns and all of them lie beyond it (by a tolerance for depth
    noise), and the bin holds at least `density_fraction` of the frame's typical returns
    per bin, so a bin half-blocked by the obstacle's edge does not clear it.
    """
    remembered = np.asarray(remembered_sensor, dtype=np.float64).reshape(-1, 3)
    if not len(remembered) or not len(frame_sensor):
        return np.zeros(len(remembered), dtype=bool)
    remembered_bins, remembered_range = direction_bins(remembered)
    frame_bins, frame_range = direction_bins(_within_cone(remembered, frame_sensor))
    wanted, slot_of = np.unique(remembered_bins, return_inverse=True)
    position = np.searchsorted(wanted, frame_bins)
    position = np.minimum(position, len(wanted) - 1)
    hit = wanted[position] == frame_bins
    slots, ranges = position[hit], frame_range[hit]
    nearest = np.full(len(wanted), math.inf)
    np.minimum.at(nearest, slots, ranges)
    counts = np.bincount(slots, minlength=len(wanted))
    occupied = np.bincount(frame_bins)
    occupied = occupied[occupied > 0]
    typical = float(np.median(occupied)) if len(occupied) else 0.0
    dense = counts >= max(1.0, density_fraction * typical)
    margin = tolerance + relative_tolerance * remembered_range
    return dense[slot_of] & (nearest[slot_of] > remembered_range + margin)


def clusters(points: np.ndarray, link: float) -> np.ndarray:
    """Label (K,) of each (K, 2+) point: points closer than `link` in the plane are joined.

    The memory holds a few hundred points, so the O(K^2) distance matrix is cheaper than a
    spatial index; labels come from repeated minimum propagation over it.
    """
    points = np.asarray(points, dtype=np.float64).reshape(len(points), -1)[:, :2]
    count = len(points)
    if count == 0:
        return np.zeros(0, dtype=np.int64)
    difference = points[:, None, :] - points[None, :, :]
    joined = np.einsum("ijk,ijk->ij", difference, difference) <= link * link
    labels = np.arange(count)
    while True:
        spread = np.where(joined, labels[None, :], count).min(axis=1)
        if np.array_equal(spread, labels):
            return labels
        labels = spread


def objects_seen_through(points: np.ndarray, through: np.ndarray, testable: np.ndarray,
                         link: float = 0.08, share: float = 0.5) -> np.ndarray:
    """Which remembered points belong to an object that has gone.

    through: the points the frame sees past (seen_through); testable: those in a direction
    the sensor has rays in at all. An object (cluster) with testable points, at least
    `share` of which are seen through, is gone with all its points.
    """
    if not len(points):
        return np.zeros(0, dtype=bool)
    labels = clusters(points, link)
    tested = np.bincount(labels, weights=testable, minlength=len(points))
    cleared = np.bincount(labels, weights=through & testable, minlength=len(points))
    gone = (tested > 0) & (cleared >= share * np.maximum(tested, 1))
    return gone[labels]


def _within_cone(remembered: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """The frame points in the cone of directions the remembered points span (plus two
    bins), found by tangents instead of angles: most of a frame lies elsewhere, and the
    angles of every point cost more than the rest of the test."""
    frame = np.asarray(frame, dtype=np.float32).reshape(-1, 3)
    forward = remembered[:, 0]
    if np.any(forward < 0.05 * np.linalg.norm(remembered, axis=1)):
        return frame  # directions to the side or behind (a lidar): test them all
    margin = math.tan(math.radians(2.0 * BIN_DEGREES))
    lateral, vertical = remembered[:, 1] / forward, remembered[:, 2] / forward
    x = frame[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        tangent_y, tangent_z = frame[:, 1] / x, frame[:, 2] / x
    keep = x > 1e-3
    keep &= (tangent_y >= lateral.min() - margin) & (tangent_y <= lateral.max() + margin)
    keep &= (tangent_z >= vertical.min() - margin) & (tangent_z <= vertical.max() + margin)
    return frame[keep]
