"""Scenario description of a synthetic vineyard, loaded from YAML.

Every field has a default so a scenario file only states what differs from the default straight
1.5 m row; every value is checked when the dataclass is built, so a typo in a CI scenario fails
loudly with the field's dotted path instead of silently producing a different world.

Conventions: `along` is arc length along the row centre line from the first plant (metres),
`lateral` is the signed perpendicular offset from the centre line, positive to the left (+y of
a rover driving down the row). Row index k > 0 is the k-th plant row on the left, k < 0 on the
right; |k| = 1 are the two rows bounding the driven lane.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from vineyard_nav.core.geometry import LaneMode
from vineyard_nav.sim.scenario_sections import (
    SENSORS,
    BlockSettings,
    HeadlandSettings,
    LidarSettings,
    OdometrySettings,
    PersonSettings,
    parse_colour,
)
from vineyard_nav.sim.variety import (
    GRASS_COLOURINGS,
    TRELLIS_FORMS,
    CoverCropSettings,
    LeaflessSettings,
    VarietySettings,
)

ROW_SHAPES = ("straight", "arc", "s_curve")
OBSTACLE_KINDS = ("box", "post")
ROVER_TYPES = ("jackal", "husky")
SIDES = ("left", "right")


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


@dataclass(frozen=True)
class RowSettings:
    """Shape of the row centre line and how many plant rows flank it."""

    shape: str = "straight"
    length: float = 20.0
    spacing: float = 1.5
    rows_per_side: int = 2
    arc_radius: float = 40.0
    s_curve_amplitude: float = 1.5

    def __post_init__(self) -> None:
        _require(self.shape in ROW_SHAPES, f"row.shape must be one of {ROW_SHAPES}")
        _require(2.0 <= self.length <= 1000.0, "row.length must be within [2, 1000] m")
        _require(0.8 <= self.spacing <= 8.0, "row.spacing must be within [0.8, 8] m")
        _require(1 <= self.rows_per_side <= 5, "row.rows_per_side must be within [1, 5]")
        outermost = (self.rows_per_side - 0.5) * self.spacing
        if self.shape == "arc":
            _require(
                abs(self.arc_radius) > outermost + 1.0,
                "row.arc_radius must exceed the outermost row offset by more than 1 m",
            )
            _require(
                self.length / abs(self.arc_radius) <= math.radians(100.0),
                "row.length / row.arc_radius must not turn the row by more than 100 degrees",
            )
        if self.shape == "s_curve":
            _require(
                abs(self.s_curve_amplitude) <= 0.25 * self.length,
                "row.s_curve_amplitude must be at most a quarter of row.length",
            )


@dataclass(frozen=True)
class PlantSettings:
    """Vine layout and appearance; canopy heights are above the local ground.

    trellis picks the canopy form (TRELLIS_FORMS), variety the plant-to-plant variation and
    leafless the winter look; their defaults are a uniform vertical-shoot-positioned row.
    """

    spacing: float = 1.1
    jitter: float = 0.08
    trunk_radius: float = 0.04
    trunk_height: float = 0.9
    canopy_bottom: float = 0.5
    canopy_top: float = 1.8
    canopy_width: float = 0.45
    canopy_density: float = 0.8
    missing_fraction: float = 0.0
    missing: tuple[tuple[int, int], ...] = ()
    trellis: str = "vsp"
    variety: VarietySettings = field(default_factory=VarietySettings)
    leafless: LeaflessSettings = field(default_factory=LeaflessSettings)

    def __post_init__(self) -> None:
        _require(self.trellis in TRELLIS_FORMS, f"plants.trellis must be one of {TRELLIS_FORMS}")
        _require(0.3 <= self.spacing <= 5.0, "plants.spacing must be within [0.3, 5] m")
        _require(
            0.0 <= self.jitter <= 0.4 * self.spacing,
            "plants.jitter must be within [0, 0.4 * plants.spacing]",
        )
        _require(0.005 <= self.trunk_radius <= 0.2, "plants.trunk_radius must be in [0.005, 0.2]")
        _require(0.1 <= self.trunk_height <= 3.0, "plants.trunk_height must be in [0.1, 3] m")
        _require(self.canopy_bottom >= 0.0, "plants.canopy_bottom must be >= 0")
        _require(
            self.canopy_top > self.canopy_bottom + 0.1,
            "plants.canopy_top must exceed plants.canopy_bottom by more than 0.1 m",
        )
        _require(self.canopy_top <= 4.0, "plants.canopy_top must be <= 4 m")
        _require(0.05 <= self.canopy_width <= 2.0, "plants.canopy_width must be in [0.05, 2] m")
        _require(0.0 < self.canopy_density <= 1.0, "plants.canopy_density must be in (0, 1]")
        _require(
            0.0 <= self.missing_fraction < 1.0, "plants.missing_fraction must be in [0, 1)"
        )
        for row, index in self.missing:
            _require(row != 0, "plants.missing: row index 0 does not exist (use +-1, +-2, ...)")
            _require(index >= 0, "plants.missing: plant index must be >= 0")


@dataclass(frozen=True)
class PostSettings:
    """Trellis posts: end posts bound each row, line posts stand between plants; trellis wires
    run from end post to end post at wire_heights above the ground (none by default)."""

    end_posts: bool = True
    line_post_every: int = 0
    height: float = 2.0
    radius: float = 0.05
    end_post_gap: float = 0.5
    wire_heights: tuple[float, ...] = ()
    wire_radius: float = 0.003

    def __post_init__(self) -> None:
        _require(self.line_post_every >= 0, "posts.line_post_every must be >= 0 (0 = none)")
        _require(0.3 <= self.height <= 4.0, "posts.height must be within [0.3, 4] m")
        _require(0.01 <= self.radius <= 0.3, "posts.radius must be within [0.01, 0.3] m")
        _require(0.0 <= self.end_post_gap <= 3.0, "posts.end_post_gap must be in [0, 3] m")
        _require(all(0.1 <= h <= self.height for h in self.wire_heights),
                 "posts.wire_heights must be within [0.1 m, posts.height]")
        _require(0.001 <= self.wire_radius <= 0.02, "posts.wire_radius must be in [1, 20] mm")


@dataclass(frozen=True)
class PergolaSettings:
    """An overhead foliage roof that hides the sky, as in the paper's pergola vineyard."""

    enabled: bool = False
    height: float = 2.3
    thickness: float = 0.3
    density: float = 0.85

    def __post_init__(self) -> None:
        _require(1.2 <= self.height <= 5.0, "pergola.height must be within [1.2, 5] m")
        _require(0.05 <= self.thickness <= 1.5, "pergola.thickness must be in [0.05, 1.5] m")
        _require(0.0 < self.density <= 1.0, "pergola.density must be in (0, 1]")


@dataclass(frozen=True)
class TerrainSettings:
    """Smooth ground: a plane with slope and cross slope plus random bumps."""

    slope_deg: float = 0.0
    cross_slope_deg: float = 0.0
    bump_height: float = 0.0
    bump_wavelength: float = 2.0
    resolution: float = 0.2

    def __post_init__(self) -> None:
        _require(abs(self.slope_deg) <= 20.0, "terrain.slope_deg must be within +-20 degrees")
        _require(
            abs(self.cross_slope_deg) <= 20.0, "terrain.cross_slope_deg must be within +-20 deg"
        )
        _require(0.0 <= self.bump_height <= 0.3, "terrain.bump_height must be in [0, 0.3] m")
        _require(
            0.3 <= self.bump_wavelength <= 20.0, "terrain.bump_wavelength must be in [0.3, 20] m"
        )
        _require(0.05 <= self.resolution <= 1.0, "terrain.resolution must be in [0.05, 1] m")


@dataclass(frozen=True)
class GrassSettings:
    """Grass tufts everywhere, optional tall weeds that can look like a row, and an optional
    dense cover crop in the lanes; colour and weed_colour are GRASS_COLOURINGS.

    Grass up to 0.12 m stays below the perception pipeline's ground cut; taller grass (rough
    ground, unmown lanes) deliberately rises above it.
    """

    density: float = 0.0
    max_height: float = 0.12
    weeds: int = 0
    weed_height: float = 0.5
    colour: str = "green"
    weed_colour: str = "green"
    cover_crop: CoverCropSettings = field(default_factory=CoverCropSettings)

    def __post_init__(self) -> None:
        _require(0.0 <= self.density <= 60.0, "grass.density must be in [0, 60] tufts per m^2")
        _require(0.02 <= self.max_height <= 0.35, "grass.max_height must be in [0.02, 0.35] m")
        _require(self.colour in GRASS_COLOURINGS,
                 f"grass.colour must be one of {GRASS_COLOURINGS}")
        _require(self.weed_colour in GRASS_COLOURINGS,
                 f"grass.weed_colour must be one of {GRASS_COLOURINGS}")
        _require(0 <= self.weeds <= 500, "grass.weeds must be in [0, 500]")
        _require(0.15 <= self.weed_height <= 1.5, "grass.weed_height must be in [0.15, 1.5] m")


@dataclass(frozen=True)
class ObstacleSettings:
    """A static obstacle in the row; size is (length along row, width, height), posts use
    size[0] as diameter."""

    id: str = "obstacle"
    kind: str = "box"
    along: float = 8.0
    lateral: float = 0.0
    size: tuple[float, float, float] = (0.4, 0.4, 0.5)
    yaw_deg: float = 0.0
    colour: str = "#8c8c8c"

    def __post_init__(self) -> None:
        _require(bool(self.id), "obstacles[].id must be a non-empty string")
        _require(self.kind in OBSTACLE_KINDS, f"obstacles[].kind must be one of {OBSTACLE_KINDS}")
        _require(len(self.size) == 3, "obstacles[].size must be [length, width, height]")
        _require(all(0.02 <= s <= 5.0 for s in self.size), "obstacles[].size must be in [0.02, 5]")
        parse_colour(self.colour)


@dataclass(frozen=True)
class TargetSettings:
    """A target object (fruit box) beside the lane; lateral None puts it at the canopy foot."""

    id: str = "target"
    along: float = 10.0
    side: str = "left"
    lateral: float | None = None
    size: tuple[float, float, float] = (0.5, 0.35, 0.3)
    colour: str = "red"

    def __post_init__(self) -> None:
        _require(bool(self.id), "targets[].id must be a non-empty string")
        _require(self.side in SIDES, f"targets[].side must be one of {SIDES}")
        _require(len(self.size) == 3, "targets[].size must be [length, width, height]")
        _require(all(0.05 <= s <= 2.0 for s in self.size), "targets[].size must be in [0.05, 2]")
        if self.lateral is not None:
            sign = 1.0 if self.side == "left" else -1.0
            _require(self.lateral * sign >= 0.0, "targets[].lateral must lie on targets[].side")
        parse_colour(self.colour)


@dataclass(frozen=True)
class MountSettings:
    """Optional override of the rover preset's camera mount (metres, degrees); a field left
    out keeps the preset's value, so a scenario can change only the pitch."""

    x: float | None = None
    y: float | None = None
    z: float | None = None
    roll_deg: float | None = None
    pitch_deg: float | None = None
    yaw_deg: float | None = None

    def __post_init__(self) -> None:
        if self.z is not None:
            _require(0.05 <= self.z <= 3.0, "camera.mount.z must be within [0.05, 3] m")
        if self.pitch_deg is not None:
            _require(abs(self.pitch_deg) <= 60.0, "camera.mount.pitch_deg must be within +-60")


@dataclass(frozen=True)
class CameraSettings:
    """Depth camera model; defaults are a D455 at its 424x240 depth mode."""

    width: int = 424
    height: int = 240
    horizontal_fov_deg: float = 87.0
    vertical_fov_deg: float = 58.0
    min_range: float = 0.4
    max_range: float = 6.0
    noise_coefficient: float = 0.002
    dropout_fraction: float = 0.02
    colour_noise: float = 4.0
    mount: MountSettings | None = None

    def __post_init__(self) -> None:
        _require(16 <= self.width <= 1920, "camera.width must be within [16, 1920]")
        _require(16 <= self.height <= 1200, "camera.height must be within [16, 1200]")
        _require(10.0 <= self.horizontal_fov_deg <= 150.0, "camera.horizontal_fov_deg invalid")
        _require(10.0 <= self.vertical_fov_deg <= 150.0, "camera.vertical_fov_deg invalid")
        _require(0.0 < self.min_range < self.max_range, "camera needs 0 < min_range < max_range")
        _require(self.max_range <= 65.0, "camera.max_range must be <= 65 m (uint16 mm depth)")
        _require(self.noise_coefficient >= 0.0, "camera.noise_coefficient must be >= 0")
        _require(0.0 <= self.dropout_fraction < 1.0, "camera.dropout_fraction must be in [0, 1)")
        _require(self.colour_noise >= 0.0, "camera.colour_noise must be >= 0")


@dataclass(frozen=True)
class StartSettings:
    """Start pose relative to the row: along the centre line, lateral offset, heading error."""

    along: float = 0.5
    offset: float = 0.0
    heading_deg: float = 0.0

    def __post_init__(self) -> None:
        _require(abs(self.heading_deg) <= 90.0, "start.heading_deg must be within +-90")


@dataclass(frozen=True)
class GoalSettings:
    """The goal sits on the centre line this far past the last plant (the row end)."""

    beyond_end: float = 0.5

    def __post_init__(self) -> None:
        _require(-5.0 <= self.beyond_end <= 10.0, "goal.beyond_end must be within [-5, 10] m")


@dataclass(frozen=True)
class Scenario:
    """A complete synthetic vineyard run: world, sensor, rover and task.

    drawn lists (parameter, value) pairs of a world drawn from a family (sim.families), so a
    run's report can say which world it drove; hand-written scenarios leave it empty.
    """

    name: str = "straight_1p5"
    description: str = ""
    drawn: tuple[tuple[str, str], ...] = ()
    seed: int = 0
    lane_mode: str = "centre"
    rover: str = "jackal"
    row: RowSettings = field(default_factory=RowSettings)
    plants: PlantSettings = field(default_factory=PlantSettings)
    posts: PostSettings = field(default_factory=PostSettings)
    pergola: PergolaSettings = field(default_factory=PergolaSettings)
    terrain: TerrainSettings = field(default_factory=TerrainSettings)
    grass: GrassSettings = field(default_factory=GrassSettings)
    obstacles: tuple[ObstacleSettings, ...] = ()
    targets: tuple[TargetSettings, ...] = ()
    camera: CameraSettings = field(default_factory=CameraSettings)
    start: StartSettings = field(default_factory=StartSettings)
    goal: GoalSettings = field(default_factory=GoalSettings)
    odometry: OdometrySettings = field(default_factory=OdometrySettings)
    people: tuple[PersonSettings, ...] = ()
    sensor: str = "camera"
    lidar: LidarSettings = field(default_factory=LidarSettings)
    block: BlockSettings = field(default_factory=BlockSettings)
    headland: HeadlandSettings = field(default_factory=HeadlandSettings)

    def __post_init__(self) -> None:
        _require(bool(self.name), "name must be a non-empty string")
        _require(self.seed >= 0, "seed must be >= 0")
        modes = tuple(mode.value for mode in LaneMode)
        _require(self.lane_mode in modes, f"lane_mode must be one of {modes}")
        _require(self.rover in ROVER_TYPES, f"rover must be one of {ROVER_TYPES}")
        _require(self.sensor in SENSORS, f"sensor must be one of {SENSORS}")
        ids = [item.id for item in (*self.obstacles, *self.targets, *self.people)]
        _require(len(ids) == len(set(ids)), "obstacle, target and person ids must be unique")
        span = (-5.0, self.row.length + 10.0)
        for item in (*self.obstacles, *self.targets):
            _require(
                span[0] <= item.along <= span[1],
                f"{item.id}.along must be within [{span[0]}, {span[1]}] m",
            )
        for person in self.people:
            _require(all(span[0] <= waypoint.along <= span[1] for waypoint in person.path),
                     f"{person.id}.path[].along must be within [{span[0]}, {span[1]}] m")
        _require(
            -10.0 <= self.start.along <= self.row.length,
            "start.along must be within [-10, row.length] m",
        )
        _require(
            abs(self.start.offset) < 0.5 * self.row.spacing,
            "start.offset must lie inside the lane (|offset| < row.spacing / 2)",
        )
        right, left = self.block.rows_on_sides(self.row.rows_per_side)
        for row, _ in self.plants.missing:
            _require(
                -right <= row <= left,
                f"plants.missing row {row} exceeds row.rows_per_side and the block",
            )
        for row, offset in self.block.row_end_offsets:
            _require(-right <= row <= left, f"block.row_end_offsets row {row} is not in the block")
            _require(offset > -self.row.length + 2.0,
                     "block.row_end_offsets must leave every row at least 2 m long")
        _require(self.block.row_length_jitter <= 0.5 * self.row.length,
                 "block.row_length_jitter must be at most half of row.length")
        if self.row.shape == "arc":
            _require(abs(self.row.arc_radius) > (max(right, left) - 0.5) * self.row.spacing + 1.0,
                     "row.arc_radius must exceed the block's outermost row offset by 1 m")
        if self.headland.start_boundary:
            _require(self.start.along > 1.0 - self.headland.depth,
                     "start.along must lie at least 1 m inside the start-end boundary")

    @property
    def lane(self) -> LaneMode:
        return LaneMode(self.lane_mode)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> Scenario:
        """Build and validate from plain data (as parsed from YAML); unknown keys are errors."""
        return _build(cls, {} if data is None else data, "")

    @classmethod
    def from_yaml(cls, path: str | Path) -> Scenario:
        with open(path, encoding="utf-8") as stream:
            data = yaml.safe_load(stream)
        try:
            return cls.from_dict(data)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from error

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _build(cls: type, data: Any, path: str) -> Any:
    """Recursive converter driven by the dataclass annotations, with dotted error paths."""
    if not isinstance(data, dict):
        raise ValueError(f"{path or 'scenario'} must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {item.name for item in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{path or 'scenario'}: unknown key(s) {unknown}")
    values = {
        name: _convert(hints[name], value, f"{path}.{name}" if path else name)
        for name, value in data.items()
    }
    try:
        return cls(**values)
    except TypeError as error:
        raise ValueError(f"{path or 'scenario'}: {error}") from error


def _convert(hint: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(hint)
    arguments = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in arguments:
            return None
        inner = [argument for argument in arguments if argument is not type(None)]
        return _convert(inner[0], value, path)
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, path)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ValueError(f"{path} must be a list")
        if len(arguments) == 2 and arguments[1] is Ellipsis:
            return tuple(
                _convert(arguments[0], item, f"{path}[{index}]")
                for index, item in enumerate(value)
            )
        if len(value) != len(arguments):
            raise ValueError(f"{path} must have {len(arguments)} elements")
        return tuple(
            _convert(argument, item, f"{path}[{index}]")
            for index, (argument, item) in enumerate(zip(arguments, value, strict=True))
        )
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{path} must be true or false")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{path} must be an integer")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{path} must be a number")
        if not math.isfinite(value):
            raise ValueError(f"{path} must be finite")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{path} must be a string")
        return value
    raise ValueError(f"{path}: unsupported field type {hint}")
