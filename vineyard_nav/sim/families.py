"""Randomised vineyard families: complete scenarios drawn per seed over realistic ranges.

A tuned row follower can be right on every world it was tuned on and wrong on the next
vineyard. A family describes a kind of vineyard (curved rows, rough ground, a pergola, winter
vines...) by ranges rather than values; draw_scenario(family, seed) draws one complete,
validated Scenario from them, so an accuracy claim can be checked over many drawn worlds
instead of a handful of hand-made ones.

Every family draws the same shared parts (vines and their variety, grass, terrain, camera
mount and noise, start pose) and then its own; every value drawn or derived is recorded under
its scenario path in Scenario.drawn, so a run's report can say which world it drove. A draw
is deterministic for (family, seed). Each drawn world is drivable: the lane between the
widest canopies leaves the rover LANE_MARGIN on each side, the start pose lies inside the
lane, and row curvature stays within what the scenario validator allows (lane_obstructions
checks a built world against its rover).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from vineyard_nav.sim.canopy import widest_canopy_factor
from vineyard_nav.sim.centerline import centre_line
from vineyard_nav.sim.collision import Shape
from vineyard_nav.sim.rover import rover_spec
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.variety import GRASS_COLOURINGS, VarietySettings
from vineyard_nav.sim.world import VineyardWorld

# Free width the rover keeps on each side between the widest canopies (or trunks) of its lane.
LANE_MARGIN = 0.2
ROWS_PER_SIDE = 2
# Rows this wide are driven by the Husky; between these, either rover.
HUSKY_SPACING = 2.8
EITHER_ROVER_SPACING = 2.2
# A lane-keeping task off the centre needs a half lane this much wider than the rover.
HALF_LANE_SLACK = 0.1
GRASS_COLOUR_WEIGHTS = (0.5, 0.3, 0.2)
# LIDAR FAMILY, to add once the scenario has the `sensor` and `lidar` settings: the lidar as
# the main sensor over a world of any other family, mounted LIDAR_MOUNT_HEIGHTS (m) high.
#     def _lidar(draws: Draws) -> None:
#         world = FAMILIES[int(draws.rng.integers(len(FAMILIES)))]
#         draws.note("lidar.world_family", world)
#         FAMILY_DRAWS[world](draws)
#         draws.set("sensor", "lidar")
#         draws.uniform("lidar.mount.z", *LIDAR_MOUNT_HEIGHTS, digits=2)
#         draws.uniform("lidar.range_noise", 0.005, 0.03, digits=3)
#     FAMILY_DRAWS["lidar"] = _lidar  # after FAMILIES is taken, so it lists the others
LIDAR_MOUNT_HEIGHTS = (0.5, 1.8)


class Draws:
    """A family's random source that writes each value into the scenario data it builds, at
    its dotted scenario path, and remembers it for Scenario.drawn."""

    def __init__(self, family: str, seed: int) -> None:
        self.rng = np.random.default_rng([zlib.crc32(family.encode()), seed])
        self.data: dict[str, Any] = {}
        self.values: dict[str, str] = {}

    def set(self, path: str, value: Any) -> Any:
        """Put a value (drawn or derived) at its scenario path and record it."""
        *parents, leaf = path.split(".")
        node = self.data
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = value
        self.note(path, value)
        return value

    def note(self, key: str, value: Any) -> None:
        """Record a derived quantity that is not itself a scenario field."""
        if isinstance(value, float):
            text = f"{value:.4g}"
        elif isinstance(value, list | tuple):
            text = "[" + ", ".join(f"{item:.4g}" if isinstance(item, float) else str(item)
                                   for item in value) + "]"
        else:
            text = str(value)
        self.values[key] = text

    def get(self, path: str, default: Any = None) -> Any:
        node: Any = self.data
        for key in path.split("."):
            if not isinstance(node, dict) or key not in node:
                return default
            node = node[key]
        return node

    def uniform(self, path: str, low: float, high: float, digits: int = 3) -> float:
        return self.set(path, round(float(self.rng.uniform(low, high)), digits))

    def uniform_note(self, key: str, low: float, high: float, digits: int = 3) -> float:
        """A drawn quantity from which scenario fields are derived (recorded, not set)."""
        value = round(float(self.rng.uniform(low, high)), digits)
        self.note(key, value)
        return value

    def integer(self, path: str, low: int, high: int) -> int:
        """Uniform over low..high inclusive."""
        return self.set(path, int(self.rng.integers(low, high + 1)))

    def choice(self, path: str, options: Sequence[str], weights: Sequence[float] | None = None
               ) -> str:
        probabilities = None if weights is None else np.asarray(weights) / np.sum(weights)
        return self.set(path, str(options[int(self.rng.choice(len(options), p=probabilities))]))

    def sign(self) -> float:
        return 1.0 if self.rng.random() < 0.5 else -1.0


# --- shared parts ------------------------------------------------------------------------------


def _row(draws: Draws, spacing: tuple[float, float], length: tuple[float, float] = (15.0, 30.0)
         ) -> float:
    draws.set("row.shape", "straight")
    draws.uniform("row.length", *length, digits=1)
    draws.set("row.rows_per_side", ROWS_PER_SIDE)
    return draws.uniform("row.spacing", *spacing, digits=2)


def _rover(draws: Draws, spacing: float) -> str:
    if spacing >= HUSKY_SPACING:
        return draws.set("rover", "husky")
    if spacing >= EITHER_ROVER_SPACING:
        return draws.choice("rover", ("jackal", "husky"))
    return draws.set("rover", "jackal")


# Canopy ranges per trellis form: band bottom and top above the ground, full width (m).
CANOPY_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "vsp": {"canopy_bottom": (0.35, 0.7), "canopy_top": (1.5, 2.1), "canopy_width": (0.35, 0.65)},
    "hedge": {"canopy_bottom": (0.3, 0.6), "canopy_top": (1.8, 2.4), "canopy_width": (0.5, 0.9)},
    "sprawl": {"canopy_bottom": (0.7, 1.0), "canopy_top": (1.8, 2.2),
               "canopy_width": (0.7, 1.1)},
}


def _vines(draws: Draws, row_spacing: float, trellis: Sequence[float] = (0.6, 0.25, 0.15),
           **ranges: tuple[float, float]) -> str:
    """Plant layout, canopy form and size, and plant-to-plant variety. trellis weighs vsp,
    hedge and sprawl (a sprawl's wide top needs rows of 2 m or more); ranges override the
    plant and canopy ranges by field name."""
    weights = list(trellis)
    if row_spacing < 2.0:
        weights[2] = 0.0
    form = draws.choice("plants.trellis", ("vsp", "hedge", "sprawl"), weights)
    limits = {"spacing": (0.8, 1.5), "jitter": (0.02, 0.1), "trunk_radius": (0.03, 0.06),
              "trunk_height": (0.6, 1.0), **CANOPY_RANGES[form],
              "canopy_density": (0.5, 0.95), **ranges}
    for name in ("spacing", "jitter", "trunk_radius", "trunk_height", "canopy_bottom",
                 "canopy_top", "canopy_width", "canopy_density"):
        draws.uniform(f"plants.{name}", *limits[name])
    _variety(draws, lean=limits.get("trunk_lean_deg", (0.0, 12.0)))
    return form


def _variety(draws: Draws, lean: tuple[float, float] = (0.0, 12.0)) -> None:
    draws.uniform("plants.variety.vigour_spread", 0.0, 0.3)
    draws.uniform("plants.variety.weak_fraction", 0.0, 0.12)
    draws.uniform("plants.variety.width_spread", 0.0, 0.25)
    draws.uniform("plants.variety.height_spread", 0.0, 0.12)
    draws.uniform("plants.variety.lumpiness", 0.0, 1.0, digits=2)
    draws.uniform("plants.variety.trunk_lean_deg", *lean, digits=1)


def _grass(draws: Draws, density: tuple[float, float] = (0.0, 40.0),
           height: tuple[float, float] = (0.04, 0.12), weeds: tuple[int, int] = (0, 30)) -> None:
    draws.uniform("grass.density", *density, digits=1)
    draws.uniform("grass.max_height", *height)
    draws.choice("grass.colour", GRASS_COLOURINGS, GRASS_COLOUR_WEIGHTS)
    draws.integer("grass.weeds", *weeds)
    draws.uniform("grass.weed_height", 0.3, 0.6, digits=2)
    draws.choice("grass.weed_colour", GRASS_COLOURINGS, GRASS_COLOUR_WEIGHTS)


def _terrain(draws: Draws, slope: float = 3.0, cross_slope: tuple[float, float] = (0.0, 2.0),
             bump_slope: tuple[float, float] = (0.0, 1.5)) -> None:
    """Slopes in degrees; bump_slope is the RMS slope of the bumps. The bumps' heights have
    a standard deviation of bump_height / 2 and wavelengths near bump_wavelength, so their
    RMS slope is about pi * bump_height / wavelength; the height follows from the slope."""
    draws.uniform("terrain.slope_deg", -slope, slope, digits=1)
    draws.set("terrain.cross_slope_deg",
              round(draws.sign() * float(draws.rng.uniform(*cross_slope)), 1))
    steepness = draws.uniform_note("terrain.bump_slope_deg", *bump_slope, digits=2)
    wavelength = draws.uniform("terrain.bump_wavelength", 1.5, 4.0, digits=2)
    height = min(0.3, wavelength * math.tan(math.radians(steepness)) / math.pi)
    draws.set("terrain.bump_height", round(height, 4))


def _sensor(draws: Draws, pitch: tuple[float, float] = (0.0, 15.0)) -> None:
    """Camera mount height and downward pitch, depth noise and dropouts of a D455-like unit."""
    draws.uniform("camera.mount.z", 0.35, 0.8, digits=2)
    draws.uniform("camera.mount.pitch_deg", *pitch, digits=1)
    draws.uniform("camera.noise_coefficient", 0.001, 0.004, digits=4)
    draws.uniform("camera.dropout_fraction", 0.0, 0.08)


def _encroachment(draws: Draws) -> float:
    """How far the solid or visible parts of a row reach from its row line into the lane: the
    widest canopy a variety can draw, or a leaning trunk at bumper height."""
    settings = draws.get("plants", {})
    variety = VarietySettings(**settings.get("variety", {}))
    leafless = settings.get("leafless", {}).get("enabled", False)
    top = settings.get("trunk_height", 0.9)
    if leafless:
        top = settings["leafless"].get("cordon_height", 0.95)
    if draws.get("pergola.enabled", False):
        top = max(top, draws.get("pergola.height"))
    lean = math.radians(variety.trunk_lean_deg)
    trunk = (top + 0.05) * math.tan(lean) + 1.2 * settings.get("trunk_radius", 0.04)
    if leafless:
        return trunk
    canopy = 0.5 * settings.get("canopy_width", 0.45) * widest_canopy_factor(variety)
    return max(canopy, trunk)


def _fit_lane(draws: Draws, spacing: float, rover: str) -> float:
    """Narrow the canopy (keeping its form) until the rover has LANE_MARGIN on both sides;
    return the free lane width left between the rows."""
    width = rover_spec(rover).width
    room = spacing - width - 2.0 * LANE_MARGIN
    if 2.0 * _encroachment(draws) > room and not draws.get("plants.leafless.enabled", False):
        factor = widest_canopy_factor(VarietySettings(**draws.get("plants.variety", {})))
        draws.set("plants.canopy_width", round(0.98 * room / factor, 3))
    lean = draws.get("plants.variety.trunk_lean_deg", 0.0)
    while 2.0 * _encroachment(draws) > room and lean > 0.0:
        lean = round(max(0.0, lean - 1.0), 1)
        draws.set("plants.variety.trunk_lean_deg", lean)
    free = spacing - 2.0 * _encroachment(draws)
    draws.note("lane.free_width", round(free, 3))
    return free


def _task(draws: Draws, spacing: float, free_width: float, rover: str,
          half_lanes: bool = False) -> None:
    """Lane mode and start pose: within the driven lane, a little off centre and heading."""
    width = rover_spec(rover).width
    slack = 0.5 * (free_width - width) - LANE_MARGIN
    modes = ["centre"]
    if half_lanes and 0.25 * spacing - 0.5 * (spacing - free_width) > 0.5 * width + (
            HALF_LANE_SLACK):
        modes += ["left", "right"]
    draws.choice("lane_mode", modes, [2.0] + [1.0] * (len(modes) - 1))
    draws.uniform("start.along", 0.0, 1.0, digits=2)
    limit = max(0.0, min(0.15, slack))
    draws.uniform("start.offset", -limit, limit)
    draws.uniform("start.heading_deg", -5.0, 5.0, digits=1)


def _common(draws: Draws, spacing: float, *, trellis: Sequence[float] = (0.6, 0.25, 0.15),
            vines: dict[str, tuple[float, float]] | None = None,
            grass: dict[str, Any] | None = None, terrain: dict[str, Any] | None = None,
            pitch: tuple[float, float] = (0.0, 15.0), half_lanes: bool = False,
            rover: str | None = None) -> None:
    """The shared parts of every family, then the lane fit and the task; trellis, vines,
    grass, terrain and pitch narrow or widen the shared ranges."""
    if rover is None:
        rover = _rover(draws, spacing)
    else:
        draws.set("rover", rover)
    if not draws.get("plants.leafless.enabled", False):
        _vines(draws, spacing, trellis, **(vines or {}))
    _grass(draws, **(grass or {}))
    _terrain(draws, **(terrain or {}))
    _sensor(draws, pitch)
    free = _fit_lane(draws, spacing, rover)
    _task(draws, spacing, free, rover, half_lanes)


# --- families ----------------------------------------------------------------------------------


def _straight(draws: Draws) -> None:
    """Straight rows 1.5-3 m apart, driven in the centre or (where wide enough) a half lane."""
    _common(draws, _row(draws, (1.5, 3.0)), half_lanes=True)


def _curved(draws: Draws) -> None:
    """Arcs from nearly straight down to a 10 m radius, or S-curves of 10-20 m radius each
    way; the row length keeps an arc within 90 degrees of turn and an S within the shift the
    scenario allows (a quarter of its length)."""
    spacing = _row(draws, (1.5, 2.5))
    shape = draws.choice("row.shape", ("arc", "s_curve"))
    if shape == "arc":
        curvature = float(draws.rng.uniform(1.0 / 200.0, 1.0 / 10.0))
        radius = draws.set("row.arc_radius", round(draws.sign() / curvature, 2))
        longest = min(30.0, 0.95 * math.radians(90.0) * abs(radius))
        draws.uniform("row.length", min(12.0, longest), longest, digits=1)
    else:
        radius = draws.uniform_note("row.s_curve_radius", 10.0, 20.0, digits=2)
        length = draws.uniform("row.length", 0.75 * min(28.0, 1.5 * radius),
                               min(28.0, 1.5 * radius), digits=1)
        amplitude = s_curve_amplitude(length, radius)
        draws.set("row.s_curve_amplitude", round(draws.sign() * amplitude, 3))
    _common(draws, spacing)


def _rough(draws: Draws) -> None:
    """Rough ground: a 2-5 degree cross slope, bumps of 1-5 degrees RMS slope, grass up to
    0.25 m and more weeds, on a finer ground mesh."""
    _common(draws, _row(draws, (1.5, 2.5)),
            grass={"density": (25.0, 55.0), "height": (0.12, 0.25), "weeds": (10, 60)},
            terrain={"slope": 5.0, "cross_slope": (2.0, 5.0), "bump_slope": (1.0, 5.0)})
    draws.set("terrain.resolution", 0.15)


def _cover_crop(draws: Draws) -> None:
    """A sown cover crop of 150-400 blades per square metre up to 0.15-0.35 m in the lanes."""
    spacing = _row(draws, (1.6, 3.0))
    draws.uniform("grass.cover_crop.density", 150.0, 400.0, digits=0)
    draws.uniform("grass.cover_crop.height", 0.15, 0.35)
    draws.uniform("grass.cover_crop.height_spread", 0.3, 0.6, digits=2)
    draws.choice("grass.cover_crop.colour", GRASS_COLOURINGS, (0.6, 0.1, 0.3))
    draws.uniform("grass.cover_crop.band", 0.6, 0.95, digits=2)
    # A short sward under the crop also makes the soil look grassy.
    _common(draws, spacing, grass={"density": (10.0, 30.0), "height": (0.04, 0.1)})


def _gappy(draws: Draws) -> None:
    """Missing vines at random, more weak vines, and a few gaps of several vines in the two
    bounding rows."""
    spacing = _row(draws, (1.5, 3.0))
    _common(draws, spacing)
    draws.uniform("plants.missing_fraction", 0.1, 0.35, digits=2)
    draws.uniform("plants.variety.weak_fraction", 0.1, 0.3)
    plants = int(draws.get("row.length") / draws.get("plants.spacing"))
    gaps: set[tuple[int, int]] = set()
    for _ in range(int(draws.rng.integers(1, 4))):
        row = int(draws.rng.choice([-1, 1]))
        first = int(draws.rng.integers(1, max(2, plants - 5)))
        gaps |= {(row, index) for index in range(first, first + int(draws.rng.integers(2, 5)))}
    draws.set("plants.missing", [list(gap) for gap in sorted(gaps)])


def _pergola(draws: Draws) -> None:
    """A pergola over 3.5-4.5 m rows, driven by the Husky: a foliage roof over the vines,
    whose tall trunks stand close to upright beside the posts carrying the roof."""
    spacing = _row(draws, (3.5, 4.5))
    draws.set("pergola.enabled", True)
    roof = draws.uniform("pergola.height", 2.1, 2.6, digits=2)
    draws.uniform("pergola.thickness", 0.2, 0.45, digits=2)
    draws.uniform("pergola.density", 0.7, 0.95, digits=2)
    vines = {"spacing": (1.0, 2.0), "canopy_top": (1.5, min(1.9, roof - 0.3)),
             "canopy_width": (0.4, 0.7), "canopy_density": (0.4, 0.8),
             "trunk_lean_deg": (0.0, 5.0)}
    _common(draws, spacing, trellis=(1.0, 0.0, 0.0), vines=vines, pitch=(0.0, 10.0),
            half_lanes=True, rover="husky")
    draws.set("posts.height", roof)
    _line_posts(draws, 3.0, 5.0)


def _line_posts(draws: Draws, low: float, high: float) -> None:
    """Line posts about every low-high metres, in whole plant spacings."""
    every = float(draws.rng.uniform(low, high))
    draws.set("posts.line_post_every", max(1, round(every / draws.get("plants.spacing"))))


def _winter(draws: Draws) -> None:
    """Leafless vines in 1.8-2.5 m rows: trunks up to a cordon on its wire, a few canes,
    catch wires above it and a line post about every 5 m."""
    spacing = _row(draws, (1.8, 2.5))
    draws.set("plants.leafless.enabled", True)
    cordon = draws.uniform("plants.leafless.cordon_height", 0.8, 1.1, digits=2)
    draws.set("plants.trunk_height", cordon)
    draws.uniform("plants.spacing", 0.9, 1.4, digits=2)
    draws.uniform("plants.jitter", 0.02, 0.08)
    draws.uniform("plants.trunk_radius", 0.03, 0.06)
    draws.uniform("plants.leafless.cordon_radius", 0.02, 0.035)
    draws.integer("plants.leafless.canes_per_plant", 0, 8)
    draws.uniform("plants.leafless.cane_length", 0.4, 1.0, digits=2)
    draws.set("plants.variety.trunk_lean_deg", round(float(draws.rng.uniform(0.0, 12.0)), 1))
    catch_wires = int(draws.rng.integers(1, 3))
    draws.set("posts.wire_heights", [round(cordon + 0.35 * k, 2) for k in range(catch_wires + 1)])
    _line_posts(draws, 4.5, 5.5)
    _common(draws, spacing, grass={"density": (0.0, 40.0), "height": (0.03, 0.1)})


def _wide(draws: Draws) -> None:
    """Wide rows (2.8-4 m) for the Husky, with bigger, more often hedge-like canopies."""
    spacing = _row(draws, (2.8, 4.0))
    _common(draws, spacing, trellis=(0.45, 0.4, 0.15), vines={"canopy_width": (0.5, 0.9)},
            half_lanes=True, rover="husky")


FAMILY_DRAWS: dict[str, Callable[[Draws], None]] = {
    "straight": _straight,
    "curved": _curved,
    "rough": _rough,
    "cover_crop": _cover_crop,
    "gappy": _gappy,
    "pergola": _pergola,
    "winter": _winter,
    "wide": _wide,
}
FAMILIES = tuple(FAMILY_DRAWS)


def draw_scenario(family: str, seed: int) -> Scenario:
    """One complete, validated world of a family; the same (family, seed) gives the same
    scenario, whose seed is also the world's."""
    if family not in FAMILY_DRAWS:
        raise ValueError(f"unknown family {family!r}; known: {list(FAMILIES)}")
    if seed < 0:
        raise ValueError("seed must be >= 0")
    draws = Draws(family, seed)
    FAMILY_DRAWS[family](draws)
    data = draws.data
    data.update(name=f"{family}_{seed:04d}", seed=int(seed), description=_describe(family, draws),
                drawn=[[key, value] for key, value in sorted(draws.values.items())])
    return Scenario.from_dict(data)


def _describe(family: str, draws: Draws) -> str:
    get = draws.get
    parts = [f"{get('row.shape')} rows {get('row.spacing'):.2f} m apart, "
             f"{get('row.length'):.0f} m long"]
    if get("row.shape") == "arc":
        parts.append(f"radius {abs(get('row.arc_radius')):.0f} m")
    if get("row.shape") == "s_curve":
        parts.append(f"S-curve of radius {float(draws.values['row.s_curve_radius']):.0f} m")
    if get("plants.leafless.enabled"):
        parts.append(f"leafless vines, cordon at {get('plants.leafless.cordon_height'):.2f} m")
    else:
        parts.append(f"{get('plants.trellis')} canopy {get('plants.canopy_width'):.2f} m wide")
    if get("pergola.enabled"):
        parts.append(f"pergola at {get('pergola.height'):.2f} m")
    if get("grass.cover_crop.density"):
        parts.append(f"cover crop {get('grass.cover_crop.density'):.0f}/m^2 up to "
                     f"{get('grass.cover_crop.height'):.2f} m")
    parts.append(f"{get('grass.colour')} grass up to {get('grass.max_height'):.2f} m")
    parts.append(f"cross slope {get('terrain.cross_slope_deg'):.1f} deg")
    parts.append(f"{get('rover')}, camera {get('camera.mount.z'):.2f} m pitched "
                 f"{get('camera.mount.pitch_deg'):.0f} deg down")
    return f"{family} family: " + ", ".join(parts)


def s_curve_amplitude(length: float, radius: float) -> float:
    """Lateral shift of the scenario's S-curve whose tightest bend has this radius (both
    bends are equally tight), found by bisection on the centre line actually built; at most
    a quarter of the length, the validator's limit."""
    low, high = 0.0, 0.25 * length
    if smallest_radius(length, high) >= radius:
        return high
    for _ in range(40):
        middle = 0.5 * (low + high)
        if smallest_radius(length, middle) > radius:
            low = middle
        else:
            high = middle
    return low


def smallest_radius(length: float, amplitude: float) -> float:
    """Tightest radius of curvature of the S-curve centre line (inf when straight)."""
    if amplitude == 0.0:
        return math.inf
    line = centre_line("s_curve", length, s_curve_amplitude=amplitude, extension=0.5)
    delta = np.diff(line.points, axis=0)
    heading = np.unwrap(np.arctan2(delta[:, 1], delta[:, 0]))
    curvature = np.abs(np.diff(heading)) / np.linalg.norm(delta[1:], axis=1)
    return float(1.0 / max(curvature.max(), 1e-12))


def lane_obstructions(world: VineyardWorld, margin: float = 0.05, step: float = 0.2
                      ) -> list[Shape]:
    """What the rover, grown by margin on every side, would touch driving the lane's centre
    line (for its lane mode) from the start to the goal, or sitting at its start pose."""
    spec = rover_spec(world.scenario.rover)
    half_length, half_width = 0.5 * spec.length + margin, 0.5 * spec.width + margin
    line = world.lane_centre_line()
    start = world.start_pose()
    hits = list(world.collision.hits(start.x, start.y, start.yaw, half_length, half_width))
    end = world.row_length + world.scenario.goal.beyond_end
    for along in np.arange(world.scenario.start.along, end, step):
        x, y = line.point_at(along)
        hits += world.collision.hits(float(x), float(y), float(line.heading_at(along)),
                                     half_length, half_width)
    return hits
