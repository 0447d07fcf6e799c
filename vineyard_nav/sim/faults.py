"""Sensor faults that keep frames coming but spoil what is in them.

A blackout is easy to notice: no messages. The harder failures deliver frames on time with
nothing usable inside: a stereo matcher that finds no depth (IR projector off, direct sun),
a leaf or a hand right in front of the lens, mud over part of it. The camera and the lidar
model them the way the hardware produces them: an occluder is something at a fixed range on
a sensor's rays, and the sensor's own minimum range is what makes those rays invalid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

# A near object: 0.3 m in front of the lens, inside the D455's 0.4 m minimum range.
NEAR_OBJECT_RANGE = 0.3
NEAR_OBJECT_COLOUR = (50, 68, 38)
# Mud or a wet leaf stuck on the lens.
LENS_DIRT_RANGE = 0.01
LENS_DIRT_COLOUR = (78, 62, 46)
# A near object in front of a spinning lidar only blocks the beams it faces.
LIDAR_NEAR_HALF_ANGLE_DEG = 35.0
OCCLUDER_INTENSITY = 40.0


@dataclass(frozen=True)
class SensorFaults:
    """invalid_depth: every depth value invalid; near_occlusion: an object 0.3 m in front
    of the sensor; occluded_fraction: that share of the image (rows from the bottom, the
    lowest rings of a lidar) covered on the lens."""

    invalid_depth: bool = False
    near_occlusion: bool = False
    occluded_fraction: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.occluded_fraction <= 1.0:
            raise ValueError("occluded_fraction must be within [0, 1]")

    @property
    def active(self) -> bool:
        return self.invalid_depth or self.near_occlusion or self.occluded_fraction > 0.0


NO_FAULTS = SensorFaults()


@dataclass(frozen=True, eq=False)
class LensOcclusion:
    """Per ray: the range of what covers it (inf where clear) and its colour; ranges are in
    the units of the sensor's ray directions (depth for the camera, metres for the lidar)."""

    range: np.ndarray
    covered: np.ndarray
    colour: np.ndarray


def covered_rows(rows: int, fraction: float) -> int:
    """How many rows from the bottom a fraction of the image covers."""
    return min(rows, math.floor(fraction * rows + 0.5))


@lru_cache(maxsize=8)
def camera_occlusion(width: int, height: int, faults: SensorFaults) -> LensOcclusion | None:
    """What covers each pixel (row-major, as the camera's rays); None when nothing does."""
    if not (faults.near_occlusion or faults.occluded_fraction > 0.0):
        return None
    ranges = np.full((height, width), np.inf, dtype=np.float32)
    colour = np.zeros((height, width, 3), dtype=np.uint8)
    if faults.near_occlusion:
        # A flat object square to the optical axis: the same depth on every pixel.
        ranges[:] = NEAR_OBJECT_RANGE
        colour[:] = NEAR_OBJECT_COLOUR
    dirty = covered_rows(height, faults.occluded_fraction)
    if dirty:
        ranges[height - dirty:] = LENS_DIRT_RANGE
        colour[height - dirty:] = LENS_DIRT_COLOUR
    ranges = ranges.reshape(-1)
    return LensOcclusion(ranges, np.isfinite(ranges), colour.reshape(-1, 3))


def lidar_occlusion(directions: np.ndarray, faults: SensorFaults) -> LensOcclusion | None:
    """The same for a lidar's (rings, columns, 3) beams: a near object blocks the beams
    within LIDAR_NEAR_HALF_ANGLE_DEG of straight ahead, dirt the lowest rings."""
    if not (faults.near_occlusion or faults.occluded_fraction > 0.0):
        return None
    rings = directions.shape[0]
    ranges = np.full(directions.shape[:2], np.inf, dtype=np.float32)
    if faults.near_occlusion:
        ahead = directions[..., 0] >= math.cos(math.radians(LIDAR_NEAR_HALF_ANGLE_DEG))
        ranges[ahead] = NEAR_OBJECT_RANGE
    dirty = covered_rows(rings, faults.occluded_fraction)
    if dirty:
        ranges[:dirty] = LENS_DIRT_RANGE
    ranges = ranges.reshape(-1)
    colour = np.zeros((len(ranges), 3), dtype=np.uint8)
    return LensOcclusion(ranges, np.isfinite(ranges), colour)
