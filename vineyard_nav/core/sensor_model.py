"""What the depth sensor can see: its field of view, its range and where it is mounted.

Three safety checks need the sensor's geometry: whether a point should be in view (so its
absence means it is gone), where the ground must appear in every frame (so a frame without
it is blind, not empty), and whether the rover may move backwards (a forward camera never
sees behind the rover). A D455 and a VLP-16 differ in all three, so they are one small model
instead of constants scattered through the perception code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.settings import check_settings, setting


@dataclass(frozen=True, slots=True)
class SensorModelConfig:
    """The depth sensor's field of view and range; the mount comes from the camera_* pose."""

    horizontal_fov_deg: float = setting(
        87.0, "Horizontal field of view of the depth sensor [deg]: 87 for a D455, 360 for a "
        "spinning lidar, which also sees behind the rover.", minimum=10.0, maximum=360.0)
    vertical_fov_deg: float = setting(
        58.0, "Vertical field of view [deg], symmetric about the optical axis: 58 for a D455, "
        "30 for a VLP-16 (-15 to +15). Its lower edge sets where the ground must appear.",
        minimum=5.0, maximum=180.0)
    min_range: float = setting(
        0.4, "Nearest depth the sensor measures [m] (D455 about 0.4 at 848x480; check min-Z "
        "at the resolution used): anything nearer gives no point at all.",
        minimum=0.0, maximum=5.0)
    max_range: float = setting(
        6.0, "Farthest depth trusted [m] (D455 6: beyond it the 0.002 z^2 noise exceeds the "
        "border tolerance; a VLP-16 up to 100).", minimum=0.5, maximum=200.0)
    top_above_origin: float = setting(
        0.015, "Height [m] of the sensor's top above its frame's origin (the mount point): "
        "0.015 for a D455 (29 mm tall, origin on its centre line), 0.035 for a VLP-16 (72 mm "
        "tall, origin 38 mm above its base). The collision guard counts obstacles up to it.",
        minimum=0.0, maximum=1.0)

    def validate(self) -> None:
        check_settings(self)
        if self.max_range <= self.min_range:
            raise ValueError("max_range must exceed min_range")


@dataclass(frozen=True, slots=True)
class SensorModel:
    """The sensor's field of view and range with its pose in base_link (4x4, body frame:
    x along the sensor's axis, y left, z up; an optical frame is converted by the caller)."""

    config: SensorModelConfig
    sensor_to_base: np.ndarray

    @property
    def position(self) -> np.ndarray:
        return self.sensor_to_base[:3, 3]

    @property
    def top(self) -> float:
        """z of the sensor's top in base_link [m]: the rover's highest point on a mast."""
        return float(self.position[2]) + self.config.top_above_origin

    @property
    def sees_all_around(self) -> bool:
        return self.config.horizontal_fov_deg >= 359.0

    @property
    def pitch(self) -> float:
        """Downward tilt of the sensor's axis [rad] (positive looks at the ground)."""
        axis = self.sensor_to_base[:3, 0]
        return math.atan2(-axis[2], math.hypot(axis[0], axis[1]))

    def ground_patch(self, length: float, half_width: float,
                     ground_height: float = 0.0) -> tuple[float, float] | None:
        """x range of the stretch of flat ground ahead that every frame must show, or None.

        The lowest rays meet flat ground at height / tan(pitch + vfov / 2) ahead of the
        sensor; from there on, over `length`, the ground (or whatever stands on it) must give
        points. None when the lowest rays never reach the ground within range.
        """
        height = float(self.position[2]) - ground_height
        lowest = self.pitch + math.radians(0.5 * self.config.vertical_fov_deg)
        if height <= 0.0 or lowest <= math.radians(1.0):
            return None
        near = height / math.tan(min(lowest, math.radians(89.0)))
        reach = math.sqrt(max(self.config.max_range**2 - height**2, 0.0))
        near = max(near, math.sqrt(max(self.config.min_range**2 - height**2, 0.0)))
        if near + 0.5 * length > reach:
            return None
        # Half the patch's lateral extent must also lie inside the horizontal view there.
        if not self.sees_all_around:
            half_angle = math.radians(0.5 * self.config.horizontal_fov_deg)
            near = max(near, half_width / math.tan(half_angle))
        x = float(self.position[0])
        return x + near, x + min(near + length, reach)

    def in_view(self, points: np.ndarray, inset_deg: float = 2.0,
                range_inset: float = 0.05) -> np.ndarray:
        """Which (K, 3) base_link points lie well inside the field of view and range, where
        a frame without them means they are gone."""
        local = self.into_sensor(points)
        distance = np.linalg.norm(local, axis=1)
        inside = (distance >= self.config.min_range + range_inset) & (
            distance <= self.config.max_range - range_inset)
        return inside & self._in_directions(local, inset_deg)

    def in_directions(self, points: np.ndarray, inset_deg: float = 2.0) -> np.ndarray:
        """Which (K, 3) base_link points lie in a direction the sensor has rays in, at any
        range (a point nearer than min_range is tested by the rays through it)."""
        return self._in_directions(self.into_sensor(points), inset_deg)

    def into_sensor(self, points: np.ndarray) -> np.ndarray:
        """(K, 3) base_link points in the sensor's body frame."""
        points = np.asarray(points, float).reshape(-1, 3)
        base_to_sensor = np.linalg.inv(self.sensor_to_base)
        return points @ base_to_sensor[:3, :3].T + base_to_sensor[:3, 3]

    def _in_directions(self, local: np.ndarray, inset_deg: float) -> np.ndarray:
        horizontal = np.degrees(np.abs(np.arctan2(local[:, 1], local[:, 0])))
        vertical = np.degrees(np.abs(np.arctan2(local[:, 2], np.hypot(local[:, 0],
                                                                       local[:, 1]))))
        inside = vertical <= 0.5 * self.config.vertical_fov_deg - inset_deg
        if not self.sees_all_around:
            inside &= horizontal <= 0.5 * self.config.horizontal_fov_deg - inset_deg
        return inside
