"""Scenario sections for the rover's proprioception, its navigation sensor, people and the
block layout; `Scenario` (sim/scenario.py) holds one field per section.

They live beside scenario.py rather than in it so the scenario module stays a readable size;
the same rules apply: every field has a default, and every value is checked when the
dataclass is built so a typo fails with the field's dotted path.
"""

from __future__ import annotations

from dataclasses import dataclass, field


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


NAMED_COLOURS: dict[str, tuple[int, int, int]] = {
    "red": (200, 30, 25),
    "orange": (235, 120, 20),
    "yellow": (230, 200, 30),
    "blue": (30, 70, 200),
    "green": (40, 160, 60),
    "white": (235, 235, 235),
    "black": (25, 25, 25),
}


def parse_colour(colour: str) -> tuple[int, int, int]:
    """A colour name from NAMED_COLOURS or '#rrggbb', so scenarios stay readable."""
    text = colour.strip().lower()
    if text in NAMED_COLOURS:
        return NAMED_COLOURS[text]
    if len(text) == 7 and text.startswith("#"):
        try:
            return (int(text[1:3], 16), int(text[3:5], 16), int(text[5:7], 16))
        except ValueError:
            pass
    raise ValueError(f"unknown colour {colour!r}: use {sorted(NAMED_COLOURS)} or '#rrggbb'")


@dataclass(frozen=True)
class OdometrySettings:
    """Wheel odometry as a Clearpath base reports it on platform/odom/filtered.

    The scale errors are what a factory-calibrated base keeps (wheel radius, tyre wear);
    turn_slip is the skid-steer's extra over-report of rotation per rad/s of turn rate (its
    wheels slide sideways in a turn, so the encoders see more rotation than the body makes).
    The noises are the standard deviations of the reported twist at 50 Hz; the yaw-rate bias
    is a random walk, as a gyro's is.
    """

    enabled: bool = True
    linear_scale_error: float = 0.015
    yaw_rate_scale_error: float = 0.02
    turn_slip: float = 0.08
    linear_noise: float = 0.01
    yaw_rate_noise: float = 0.01
    yaw_rate_bias_walk: float = 0.0002
    initial_yaw_rate_bias: float = 0.0

    def __post_init__(self) -> None:
        _require(abs(self.linear_scale_error) <= 0.2,
                 "odometry.linear_scale_error must be within +-0.2")
        _require(abs(self.yaw_rate_scale_error) <= 0.3,
                 "odometry.yaw_rate_scale_error must be within +-0.3")
        _require(0.0 <= self.turn_slip <= 1.0, "odometry.turn_slip must be in [0, 1] s/rad")
        _require(0.0 <= self.linear_noise <= 0.5, "odometry.linear_noise must be in [0, 0.5]")
        _require(0.0 <= self.yaw_rate_noise <= 0.5,
                 "odometry.yaw_rate_noise must be in [0, 0.5]")
        _require(0.0 <= self.yaw_rate_bias_walk <= 0.01,
                 "odometry.yaw_rate_bias_walk must be in [0, 0.01] rad/s per sqrt(s)")
        _require(abs(self.initial_yaw_rate_bias) <= 0.1,
                 "odometry.initial_yaw_rate_bias must be within +-0.1 rad/s")


@dataclass(frozen=True)
class WaypointSettings:
    """Where a person is (row coordinates) `time` seconds after their trigger, and how long
    they then stand still before walking on to the next waypoint."""

    along: float = 0.0
    lateral: float = 0.0
    time: float = 0.0
    wait: float = 0.0

    def __post_init__(self) -> None:
        _require(0.0 <= self.time <= 3600.0, "people[].path[].time must be in [0, 3600] s")
        _require(0.0 <= self.wait <= 3600.0, "people[].path[].wait must be in [0, 3600] s")


PERSON_TOP_SPEED = 3.0


@dataclass(frozen=True)
class PersonSettings:
    """A person walking a timed path; size is (width across the shoulders, depth, height).

    Before the trigger the person stands at the first waypoint; the path's times count from
    the trigger: the rover's progress along the row reaching trigger_along, or the
    simulation clock reaching trigger_time (neither: the start of the run).
    """

    id: str = "person"
    path: tuple[WaypointSettings, ...] = (WaypointSettings(),)
    trigger_along: float | None = None
    trigger_time: float | None = None
    size: tuple[float, float, float] = (0.45, 0.3, 1.7)
    colour: str = "#3c5a96"
    trousers_colour: str = "#2e2e3a"

    def __post_init__(self) -> None:
        _require(bool(self.id), "people[].id must be a non-empty string")
        _require(len(self.path) >= 1, "people[].path needs at least one waypoint")
        _require(self.trigger_along is None or self.trigger_time is None,
                 "people[] takes trigger_along or trigger_time, not both")
        if self.trigger_time is not None:
            _require(self.trigger_time >= 0.0, "people[].trigger_time must be >= 0")
        width, depth, height = self.size
        _require(0.2 <= width <= 1.0, "people[].size width must be in [0.2, 1] m")
        _require(0.15 <= depth <= 0.6, "people[].size depth must be in [0.15, 0.6] m")
        _require(1.0 <= height <= 2.1, "people[].size height must be in [1, 2.1] m")
        for before, after in zip(self.path, self.path[1:], strict=False):
            leaves = before.time + before.wait
            _require(after.time >= leaves,
                     "people[].path: each waypoint's time must follow the previous time + wait")
            distance = ((after.along - before.along) ** 2
                        + (after.lateral - before.lateral) ** 2) ** 0.5
            _require(distance <= PERSON_TOP_SPEED * (after.time - leaves) + 1e-9,
                     f"people[].path: walking faster than {PERSON_TOP_SPEED} m/s")
        parse_colour(self.colour)
        parse_colour(self.trousers_colour)


SENSORS = ("camera", "lidar")


@dataclass(frozen=True)
class LidarMountSettings:
    """Pose of the lidar in base_link (metres, degrees); base_link is on the ground, so z is
    the height of the optical centre above it."""

    x: float = 0.0
    y: float = 0.0
    z: float = 1.5
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        _require(abs(self.x) <= 2.0 and abs(self.y) <= 2.0,
                 "lidar.mount.x and lidar.mount.y must be within +-2 m")
        _require(0.1 <= self.z <= 3.0, "lidar.mount.z must be within [0.1, 3] m")
        _require(abs(self.roll_deg) <= 45.0 and abs(self.pitch_deg) <= 45.0,
                 "lidar.mount.roll_deg and pitch_deg must be within +-45")
        _require(abs(self.yaw_deg) <= 180.0, "lidar.mount.yaw_deg must be within +-180")


@dataclass(frozen=True)
class LidarSettings:
    """A spinning multi-beam lidar; the defaults are a Velodyne VLP-16 on a 1.5 m mast."""

    rings: int = 16
    min_elevation_deg: float = -15.0
    max_elevation_deg: float = 15.0
    azimuth_step_deg: float = 0.2
    min_range: float = 0.4
    max_range: float = 100.0
    range_noise: float = 0.01
    dropout_fraction: float = 0.0
    rate: float = 10.0
    mount: LidarMountSettings = field(default_factory=LidarMountSettings)

    def __post_init__(self) -> None:
        _require(1 <= self.rings <= 128, "lidar.rings must be within [1, 128]")
        _require(-60.0 <= self.min_elevation_deg <= self.max_elevation_deg <= 60.0,
                 "lidar needs -60 <= min_elevation_deg <= max_elevation_deg <= 60")
        _require(self.rings == 1 or self.max_elevation_deg > self.min_elevation_deg,
                 "lidar with several rings needs max_elevation_deg > min_elevation_deg")
        _require(0.05 <= self.azimuth_step_deg <= 5.0,
                 "lidar.azimuth_step_deg must be within [0.05, 5]")
        _require(0.0 < self.min_range < self.max_range <= 300.0,
                 "lidar needs 0 < min_range < max_range <= 300 m")
        _require(0.0 <= self.range_noise <= 0.5, "lidar.range_noise must be in [0, 0.5] m")
        _require(0.0 <= self.dropout_fraction < 1.0, "lidar.dropout_fraction must be in [0, 1)")
        _require(1.0 <= self.rate <= 40.0, "lidar.rate must be within [1, 40] Hz")


@dataclass(frozen=True)
class BlockSettings:
    """More lanes beside the start lane (lane 0), for missions that turn into the next rows,
    and rows whose far ends do not line up.

    lanes_left / lanes_right count the lanes on each side of the start lane; the block gets
    the plant rows that bound them (at least row.rows_per_side on each side). Each row's far
    end moves by a uniform draw within +-row_length_jitter, and row_end_offsets sets it for
    named rows as [row, metres] pairs (positive: longer), so row ends are not all aligned.
    """

    lanes_left: int = 0
    lanes_right: int = 0
    row_length_jitter: float = 0.0
    row_end_offsets: tuple[tuple[int, float], ...] = ()

    def __post_init__(self) -> None:
        _require(0 <= self.lanes_left <= 8, "block.lanes_left must be within [0, 8]")
        _require(0 <= self.lanes_right <= 8, "block.lanes_right must be within [0, 8]")
        _require(0.0 <= self.row_length_jitter <= 5.0,
                 "block.row_length_jitter must be within [0, 5] m")
        rows = [row for row, _ in self.row_end_offsets]
        _require(0 not in rows, "block.row_end_offsets: row index 0 does not exist")
        _require(len(rows) == len(set(rows)), "block.row_end_offsets: a row is listed twice")
        _require(all(-20.0 <= offset <= 5.0 for _, offset in self.row_end_offsets),
                 "block.row_end_offsets: offsets must be within [-20, 5] m")

    def rows_on_sides(self, rows_per_side: int) -> tuple[int, int]:
        """(right, left) plant row counts: enough to bound every lane of the block."""
        return max(rows_per_side, self.lanes_right + 1), max(rows_per_side, self.lanes_left + 1)


HEADLAND_BOUNDARIES = ("none", "hedge", "fence")


@dataclass(frozen=True)
class HeadlandSettings:
    """Open ground past both row ends, optionally bounded by a hedge or a fence.

    depth is the open ground from the furthest row end to the boundary (and before the row
    starts); the boundary stands at the far end, and also at the start end when
    start_boundary is set. A hedge is a dense green wall hedge_height tall; a fence is posts
    and wires; both collide.
    """

    depth: float = 4.0
    boundary: str = "none"
    start_boundary: bool = False
    hedge_height: float = 1.8

    def __post_init__(self) -> None:
        _require(3.0 <= self.depth <= 8.0, "headland.depth must be within [3, 8] m")
        _require(self.boundary in HEADLAND_BOUNDARIES,
                 f"headland.boundary must be one of {HEADLAND_BOUNDARIES}")
        _require(not self.start_boundary or self.boundary != "none",
                 "headland.start_boundary needs a headland.boundary")
        _require(1.5 <= self.hedge_height <= 2.0,
                 "headland.hedge_height must be within [1.5, 2] m")
