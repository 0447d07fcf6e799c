"""Can the sensor see? A blind sensor told apart from an empty view.

A row end or a gap shows ground ahead with nothing in the height band. A sensor that cannot
see shows nothing at all where the ground must be: a lens covered by a leaf or mud, a depth
image blanked by low sun or fog, an object nearer than the minimum range filling the view.
To the paper's f_points test both are an empty view, yet they mean opposite things: the
first lets the rover coast out of the row, the second must stop it. The test here looks at
the rays that must reach the ground just ahead (where the sensor's lowest rays meet it):
whatever they hit, ground or an obstacle in front of it, gives points; a frame without any
there cannot have seen the way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.sensor_model import SensorModel
from vineyard_nav.core.settings import check_settings, setting


@dataclass(frozen=True, slots=True)
class VisibilityConfig:
    """When a frame counts as blind."""

    min_valid_points: int = setting(
        200, "A frame with fewer valid points than this is blind (a D455 frame at 424x240 "
        "has about 60 000, a VLP-16 sweep about 15 000).", minimum=0, maximum=1_000_000)
    min_valid_fraction: float = setting(
        0.05, "Of an organised frame (a depth image, an ordered cloud), the share of valid "
        "pixels below which it is blind: a lens covered or blanked by sun, or an object "
        "nearer than the minimum range filling the view.", minimum=0.0, maximum=1.0)
    ground_patch_length: float = setting(
        1.5, "Length [m] of the stretch of ground ahead, from where the sensor's lowest rays "
        "meet it, that every frame must show (ground, or anything standing on it).",
        minimum=0.1, maximum=10.0)
    ground_patch_half_width: float = setting(
        0.3, "Half width [m] of that stretch, centred on the rover's path.",
        minimum=0.05, maximum=3.0)
    min_patch_points: int = setting(
        20, "Fewest points [count] in the sight corridor toward that stretch of ground "
        "(ground in it, or whatever stands between the sensor and it); fewer means the "
        "sensor cannot see the way. 0 turns the test off.", minimum=0, maximum=100_000)

    def validate(self) -> None:
        check_settings(self)


@dataclass(frozen=True, slots=True)
class ViewCheck:
    """One frame's verdict, with the counts behind it for diagnostics."""

    blind: bool
    reason: str
    valid_points: int
    valid_fraction: float | None = None
    patch_points: int | None = None
    # The x range of the ground patch the corridor count was taken toward (None: no test).
    patch: tuple[float, float] | None = None

    @property
    def only_ground_missing(self) -> bool:
        """Blind by the ground-patch test alone: enough points elsewhere, none toward the
        ground just ahead (something the caller may know stands there, nearer than the
        sensor's minimum range)."""
        return self.blind and self.patch is not None

    @classmethod
    def clear(cls) -> ViewCheck:
        return cls(False, "", 0)


def check_view(points_base: np.ndarray, sensor: SensorModel | None, config: VisibilityConfig,
               pixels: int | None = None, ground_height: float = 0.0, stride: int = 1,
               valid_points: int | None = None) -> ViewCheck:
    """Whether a frame is blind.

    points_base: (N, 3) valid points in base_link (or the levelled frame: x, y along the
    ground), or every stride-th of them (the corridor count is scaled back). valid_points:
    the frame's valid point count (default N * stride). pixels: how many pixels an
    organised frame has (None for an unorganised cloud, which carries only its valid
    points). sensor: its geometry, for the ground patch (None skips that test).
    ground_height: the ground's height at the rover in the points' frame (0 when levelled).
    """
    points = np.asarray(points_base, dtype=float).reshape(-1, 3)
    valid = len(points) * stride if valid_points is None else int(valid_points)
    fraction = valid / pixels if pixels else None
    if valid < config.min_valid_points:
        return ViewCheck(True, f"only {valid} valid points", valid, fraction)
    if fraction is not None and fraction < config.min_valid_fraction:
        return ViewCheck(True, f"only {100 * fraction:.0f} % of the pixels valid", valid,
                         fraction)
    if sensor is None or config.min_patch_points == 0:
        return ViewCheck(False, "", valid, fraction)
    patch = sensor.ground_patch(config.ground_patch_length, config.ground_patch_half_width,
                                ground_height)
    if patch is None:
        return ViewCheck(False, "", valid, fraction)
    near_x = float(sensor.position[0])
    x, y = points[:, 0], points[:, 1]
    corridor = (x >= near_x) & (x <= patch[1]) & (np.abs(y) <= config.ground_patch_half_width)
    count = int(np.count_nonzero(corridor)) * max(stride, 1)
    if count < config.min_patch_points:
        return ViewCheck(True, f"no ground where it must be ({count} points toward "
                               f"{patch[0]:.1f}-{patch[1]:.1f} m ahead)", valid, fraction, count,
                         patch)
    return ViewCheck(False, "", valid, fraction, count, patch)
