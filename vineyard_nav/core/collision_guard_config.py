"""The collision guard's settings: the rover's footprint, its stop and slow-down zones, and
what counts as an obstacle.

Apart from the guard itself so the footprint sweep, the frame-rate rule and the obstacle
hold read the same zones without importing the guard.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vineyard_nav.core.settings import check_settings, setting


@dataclass(frozen=True, slots=True)
class CollisionGuardConfig:
    """The footprint, the zones and what counts as an obstacle."""

    rover_length: float = setting(
        0.508, "Footprint length [m] (Jackal 0.508, Husky 0.99).", minimum=0.1, maximum=5.0)
    rover_width: float = setting(
        0.430, "Footprint width [m] (Jackal 0.430, Husky 0.67).", minimum=0.1, maximum=5.0)
    footprint_offset: float = setting(
        0.0, "x of the footprint's centre in base_link [m] (0 for Clearpath bases).",
        minimum=-2.0, maximum=2.0)
    stop_margin: float = setting(
        0.05, "Margin [m] around the footprint and beyond the braking distance: an obstacle "
        "point this close to the swept footprint stops the rover.", minimum=0.0, maximum=1.0)
    side_margin: float = setting(
        0.02, "Margin [m] beside the footprint: small, because canopy leaves brush the sides "
        "of a rover in a narrow row without being obstacles.", minimum=0.0, maximum=0.5)
    deceleration: float = setting(
        0.8, "Braking the guard counts on [m/s^2], below the platform's (Jackal 1.5, Husky "
        "1.0) so a stop fits on wet grass.", minimum=0.05, maximum=10.0)
    reaction_time: float = setting(
        0.2, "Time [s] from a frame to the wheels acting on its stop: the frame's age, the "
        "command path and twist_mux; the rover keeps moving that long.",
        minimum=0.0, maximum=2.0)
    slowdown_time: float = setting(
        1.0, "The slow-down zone extends this many seconds of travel at the commanded speed "
        "beyond the stop zone [s].", minimum=0.0, maximum=10.0)
    slowdown_margin: float = setting(
        0.15, "Fixed extra length of the slow-down zone [m], so it exists at low speed too.",
        minimum=0.0, maximum=5.0)
    slowdown_ratio: float = setting(
        0.5, "Share of the commanded speed kept while something is in the slow-down zone.",
        minimum=0.0, maximum=1.0)
    min_height: float = setting(
        0.12, "Lowest height above the ground [m] that counts: ground roughness and short "
        "grass are below it.", minimum=0.0, maximum=2.0)
    max_height: float = setting(
        0.6, "Highest height above the ground [m] that counts for the rover's body without "
        "its sensor; the band reaches the sensor's top plus height_margin where that is "
        "higher (a Husky's camera, a lidar mast).", minimum=0.1, maximum=5.0)
    # 0.10 trades overhead canopy counted (pergola roofs, shoots) against a sagging wire or
    # a swaying branch missed; re-measured by `vineyard-nav eval --lockstep --speed 1.0
    # --no-baseline --scenarios pergola_4 turn_right_husky lidar_off_heading`.
    height_margin: float = setting(
        0.10, "Clearance [m] above the sensor's top that still counts as the rover's height: "
        "a branch or wire this little above the camera or lidar would still strike it as the "
        "rover pitches over bumps.", minimum=0.0, maximum=1.0)
    front_range: float = setting(
        4.0, "How far ahead points are considered [m]; beyond the longest stop and slow-down "
        "zone at full speed.", minimum=0.5, maximum=30.0)
    rear_range: float = setting(
        1.5, "How far behind base_link points are considered [m] (reversing, rotating).",
        minimum=0.0, maximum=30.0)
    lateral_range: float = setting(
        2.0, "Half width of the considered area [m].", minimum=0.3, maximum=30.0)
    voxel_size: float = setting(
        0.05, "Cell size [m] the points are counted in.", minimum=0.01, maximum=0.5)
    min_voxel_points: int = setting(
        3, "Fewest points a cell needs to be an obstacle: a flying pixel at a depth edge "
        "is one point, any real surface at camera or lidar density gives several.",
        minimum=1, maximum=1000)
    max_points: int = setting(
        40_000, "The frame is thinned evenly to at most this many points [count]: at 848x480 "
        "every tenth point still leaves two-centimetre spacing at 3 m.",
        minimum=1000, maximum=2_000_000)
    max_frame_age: float = setting(
        0.35, "A view older than this [s] (no frame from the sensor, or frames refused) "
        "stops the rover: never move without seeing.", minimum=0.05, maximum=5.0)
    rotation_margin_deg: float = setting(
        5.0, "Extra angle [deg] the footprint is swept through beyond its braking angle "
        "when the rover turns on the spot.", minimum=0.0, maximum=90.0)
    angular_deceleration: float = setting(
        2.0, "Angular braking the guard counts on [rad/s^2].", minimum=0.05, maximum=50.0)
    traversable_vegetation: bool = setting(
        False, "Low green vegetation (weeds, tall grass) is not an obstacle: every cell of "
        "its column has a mean excess-green index of at least vegetation_excess_green and "
        "lies below vegetation_max_height, as in the row fitter.")
    vegetation_excess_green: float = setting(
        0.15, "ExG = 2g - r - b from which a cell is vegetation.", minimum=-1.0, maximum=2.0)
    vegetation_max_height: float = setting(
        0.5, "Vegetation reaching this height [m] is an obstacle even when green.",
        minimum=0.0, maximum=3.0)
    # 0.03 trades dry weeds passed (0.02-0.37 within 2 m) against solid objects (0.00-0.01);
    # re-measured by `pytest -q test/unit/test_porosity.py` and the eval's straight family.
    vegetation_porosity: float = setting(
        0.03, "Low vegetation of any colour (dry weeds, straw) is not an obstacle when at "
        "least this share of the returns inside its silhouette come from behind it (core."
        "porosity); a crate, a post or legs end every ray inside theirs. Above 1: off.",
        minimum=0.0, maximum=1.01)
    remember_range: float = setting(
        1.5, "Obstacle points nearer than this to base_link [m] are remembered when they "
        "leave the sensor's view, until the rays show the space free again.",
        minimum=0.0, maximum=10.0)
    remember_travel: float = setting(
        3.0, "A remembered point is dropped after the rover has moved this far [m] since it "
        "was seen: its position comes from dead reckoning and drifts.",
        minimum=0.1, maximum=50.0)
    ground_tolerance: float = setting(
        0.05, "Inlier distance [m] of the guard's own ground plane fit.",
        minimum=0.005, maximum=0.5)

    def validate(self) -> None:
        check_settings(self)
        if self.max_height <= self.min_height:
            raise ValueError("max_height must exceed min_height")

    @property
    def footprint_front(self) -> float:
        return self.footprint_offset + 0.5 * self.rover_length

    @property
    def footprint_rear(self) -> float:
        return self.footprint_offset - 0.5 * self.rover_length

    def band_top(self, sensor_top: float | None) -> float:
        """Highest height above the ground [m] that counts: the body's max_height, or the
        sensor's top (its height above the ground, None: unknown) plus height_margin where
        that is higher, because the sensor is the rover's highest point."""
        if sensor_top is None or not math.isfinite(sensor_top):
            return self.max_height
        return max(self.max_height, sensor_top + self.height_margin)

    def stopping_distance(self, speed: float) -> float:
        """Distance [m] covered from a frame to standing still at `speed`."""
        speed = abs(speed)
        return speed * self.reaction_time + speed * speed / (2.0 * self.deceleration)

    def stop_zone(self, speed: float) -> float:
        """Length [m] beyond the footprint inside which a command at `speed` is cut: the
        braking distance plus stop_margin."""
        return self.stopping_distance(speed) + self.stop_margin

    def slowdown_zone(self, speed: float) -> float:
        """Length [m] beyond the footprint inside which a command at `speed` is slowed: the
        stop zone plus slowdown_time of travel and slowdown_margin."""
        return self.stop_zone(speed) + self.slowdown_time * abs(speed) + self.slowdown_margin

    def stopping_speed(self, distance: float) -> float:
        """The highest speed [m/s] that still stops within `distance`."""
        if distance <= 0.0:
            return 0.0
        a, t = self.deceleration, self.reaction_time
        return a * (math.sqrt(t * t + 2.0 * distance / a) - t)
