"""Ground mesh, grass tufts, tall weeds and a sown cover crop.

Grass up to 0.12 m stays below the perception pipeline's ground cut (about 0.12 m); tall
weeds, taller grass and a dense cover crop are the deliberate exceptions, because vegetation
seen as rows or obstacles is a reported field failure. None of it collides: a rover drives
through grass. Grass comes green, dry (yellow-brown) or flowering (green with white, yellow
and purple specks), which matters to a colour-based vegetation filter.
"""

from __future__ import annotations

import math

import numpy as np

from vineyard_nav.sim.centerline import Polyline
from vineyard_nav.sim.meshes import (
    Material,
    MeshBuilder,
    instance,
    rotation_z,
    tuft_template,
    vary_colour,
)
from vineyard_nav.sim.scenario import GrassSettings
from vineyard_nav.sim.terrain import Terrain
from vineyard_nav.sim.variety import CoverCropSettings

SOIL_COLOUR = (115, 90, 65)
GRASSY_SOIL_COLOUR = (95, 105, 60)
GRASS_COLOURS = np.array([(70, 140, 50), (95, 150, 60), (120, 150, 70), (60, 120, 45)])
DRY_GRASS_COLOURS = np.array([(170, 150, 90), (150, 125, 75), (185, 165, 105), (135, 115, 70)])
WEED_COLOURS = np.array([(80, 125, 45), (110, 135, 55)])
DRY_WEED_COLOURS = np.array([(150, 120, 70), (125, 100, 60)])
FLOWER_COLOURS = np.array([(240, 240, 230), (235, 205, 45), (145, 80, 165)])
GRASS_PALETTES = {"green": GRASS_COLOURS, "dry": DRY_GRASS_COLOURS, "flowering": GRASS_COLOURS}
WEED_PALETTES = {"green": WEED_COLOURS, "dry": DRY_WEED_COLOURS, "flowering": WEED_COLOURS}
# Share of tufts (and weeds) of a flowering sward that carry a flower head.
FLOWER_SHARE = 0.3
TUFT = tuft_template(3)
WEED = tuft_template(5)
SPECK = tuft_template(2)
# Cover crop: blades grow in tufts; side lanes (seen only through or past the vine rows) get
# SIDE_LANE_DENSITY of the blades, each that much wider, so they look as covered for a
# fraction of the triangles.
BLADES_PER_TUFT = 5
TUFT_RADIUS = 0.03
BLADE_WIDTH = 0.012
SIDE_LANE_DENSITY = 0.4
COVER_HEADLAND = 4.0
BLADE_LEAN = (0.1, 0.45)


def add_ground(
    builder: MeshBuilder,
    object_names: list[str],
    terrain: Terrain,
    bounds: tuple[tuple[float, float], tuple[float, float]],
    resolution: float,
    grassy: bool,
    rng: np.random.Generator,
) -> None:
    vertices, triangles = terrain.grid(bounds[0], bounds[1], resolution)
    object_number = len(object_names)
    object_names.append("ground")
    base = GRASSY_SOIL_COLOUR if grassy else SOIL_COLOUR
    builder.add(vertices, triangles, Material.GROUND, vary_colour(base, len(triangles), 0.08, rng),
                object_number)


def add_grass(
    builder: MeshBuilder,
    object_names: list[str],
    terrain: Terrain,
    bounds: tuple[tuple[float, float], tuple[float, float]],
    settings: GrassSettings,
    rng: np.random.Generator,
) -> None:
    """Tufts scattered uniformly over the ground bounds at the requested areal density."""
    area = (bounds[0][1] - bounds[0][0]) * (bounds[1][1] - bounds[1][0])
    count = int(rng.poisson(settings.density * area))
    if count == 0:
        return
    x = rng.uniform(*bounds[0], count)
    y = rng.uniform(*bounds[1], count)
    z = terrain.height(x, y) - 0.01
    width = rng.uniform(0.03, 0.09, count)
    height = rng.uniform(0.3, 1.0, count) * settings.max_height + 0.01
    object_number = len(object_names)
    object_names.append("grass")
    vertices, triangles = instance(
        TUFT, np.stack([width, width, height], axis=1),
        rotation_z(rng.uniform(0.0, math.pi, count)), np.stack([x, y, z], axis=1),
    )
    colours = _per_instance_colours(GRASS_PALETTES[settings.colour], count, len(TUFT[1]), rng)
    builder.add(vertices, triangles, Material.GRASS, colours, object_number)
    if settings.colour == "flowering":
        _add_flowers(builder, np.stack([x, y, z + height], axis=1), 0.4 * width,
                     Material.GRASS, object_number, rng)


def add_weeds(
    builder: MeshBuilder,
    object_names: list[str],
    terrain: Terrain,
    centre: Polyline,
    length: float,
    spacing: float,
    settings: GrassSettings,
    rng: np.random.Generator,
) -> None:
    """Tall weeds in the driven lane and under its bounding rows, where mowers miss them, and
    the cover crop sown in the lanes; both are placed in row coordinates so they follow curved
    rows. The cover crop draws from a stream of its own, so adding weeds moves no blade."""
    add_cover_crop(builder, object_names, terrain, centre, length, spacing, settings.cover_crop,
                   rng.spawn(1)[0])
    count = settings.weeds
    if count == 0:
        return
    along = rng.uniform(0.0, length, count)
    lateral = rng.uniform(-0.5 * spacing - 0.2, 0.5 * spacing + 0.2, count)
    points = centre.point_at(along) + lateral[:, None] * centre.normal_at(along)
    z = terrain.height(points[:, 0], points[:, 1]) - 0.01
    width = rng.uniform(0.15, 0.35, count)
    height = rng.uniform(0.6, 1.0, count) * settings.weed_height
    object_number = len(object_names)
    object_names.append("weeds")
    vertices, triangles = instance(
        WEED, np.stack([width, width, height], axis=1),
        rotation_z(rng.uniform(0.0, math.pi, count)), np.c_[points, z],
    )
    colours = _per_instance_colours(WEED_PALETTES[settings.weed_colour], count, len(WEED[1]),
                                    rng)
    builder.add(vertices, triangles, Material.WEED, colours, object_number)
    if settings.weed_colour == "flowering":
        _add_flowers(builder, np.c_[points, z + height], 0.15 * width, Material.WEED,
                     object_number, rng)


def add_cover_crop(
    builder: MeshBuilder,
    object_names: list[str],
    terrain: Terrain,
    centre: Polyline,
    length: float,
    spacing: float,
    settings: CoverCropSettings,
    rng: np.random.Generator,
) -> None:
    """Dense blades in the driven lane and settings.side_lanes lanes on each side, over the
    row and its headlands; each lane is sown over settings.band of its width, centred.

    A blade is one thin leaning triangle, so hundreds per square metre stay a few tens of
    thousands of triangles; blades grow in tufts of BLADES_PER_TUFT.
    """
    if settings.density <= 0.0:
        return
    half_band = 0.5 * settings.band * spacing
    span = length + 2.0 * COVER_HEADLAND
    along, lateral, widths = [], [], []
    for lane in range(-settings.side_lanes, settings.side_lanes + 1):
        share = 1.0 if lane == 0 else SIDE_LANE_DENSITY
        tufts = int(rng.poisson(share * settings.density * span * 2.0 * half_band
                                / BLADES_PER_TUFT))
        along.append(rng.uniform(-COVER_HEADLAND, length + COVER_HEADLAND, tufts))
        lateral.append(lane * spacing + rng.uniform(-half_band, half_band, tufts))
        widths.append(np.full(tufts, BLADE_WIDTH / share))
    along_all, lateral_all = np.concatenate(along), np.concatenate(lateral)
    tufts = len(along_all)
    if tufts == 0:
        return
    points = centre.point_at(along_all) + lateral_all[:, None] * centre.normal_at(along_all)
    ground = terrain.height(points[:, 0], points[:, 1]) - 0.01
    count = tufts * BLADES_PER_TUFT
    base = np.repeat(np.c_[points, ground], BLADES_PER_TUFT, axis=0)
    base[:, :2] += rng.normal(0.0, TUFT_RADIUS, (count, 2))
    facing = rng.uniform(0.0, math.pi, count)
    half_width = 0.5 * np.repeat(np.concatenate(widths), BLADES_PER_TUFT) * rng.uniform(
        0.7, 1.3, count)
    height = settings.height * rng.uniform(1.0 - settings.height_spread, 1.0, count)
    lean_direction = rng.uniform(0.0, 2.0 * math.pi, count)
    lean = height * rng.uniform(*BLADE_LEAN, count)
    side = np.stack([np.cos(facing), np.sin(facing), np.zeros(count)], axis=1) * half_width[
        :, None]
    tip = base + np.stack([lean * np.cos(lean_direction), lean * np.sin(lean_direction),
                           height], axis=1)
    vertices = np.stack([base - side, base + side, tip], axis=1).reshape(-1, 3)
    triangles = np.arange(3 * count).reshape(-1, 3)
    object_number = len(object_names)
    object_names.append("cover_crop")
    colours = _per_instance_colours(GRASS_PALETTES[settings.colour], count, 1, rng)
    builder.add(vertices, triangles, Material.GRASS, colours, object_number)
    if settings.colour == "flowering":
        tallest = np.argmax(height.reshape(tufts, BLADES_PER_TUFT), axis=1)
        heads = tip[np.arange(tufts) * BLADES_PER_TUFT + tallest]
        _add_flowers(builder, heads, np.full(tufts, 0.02), Material.GRASS, object_number, rng)


def _add_flowers(
    builder: MeshBuilder,
    tops: np.ndarray,
    sizes: np.ndarray,
    material: Material,
    object_number: int,
    rng: np.random.Generator,
) -> None:
    """Flower heads: small crossed specks in FLOWER_COLOURS on FLOWER_SHARE of the plant tops."""
    chosen = np.flatnonzero(rng.random(len(tops)) < FLOWER_SHARE)
    if len(chosen) == 0:
        return
    size = np.clip(np.asarray(sizes)[chosen], 0.012, 0.04) * rng.uniform(0.8, 1.25, len(chosen))
    translation = tops[chosen] - np.c_[np.zeros((len(chosen), 2)), 0.5 * size]
    vertices, triangles = instance(
        SPECK, np.stack([size, size, size], axis=1),
        rotation_z(rng.uniform(0.0, math.pi, len(chosen))), translation,
    )
    colours = _per_instance_colours(FLOWER_COLOURS, len(chosen), len(SPECK[1]), rng)
    builder.add(vertices, triangles, material, colours, object_number)


def _per_instance_colours(
    palette: np.ndarray, count: int, triangles_each: int, rng: np.random.Generator
) -> np.ndarray:
    base = np.repeat(palette[rng.integers(0, len(palette), count)], triangles_each, axis=0)
    shade = rng.normal(1.0, 0.1, (len(base), 1))
    return np.clip(base * shade, 0, 255).astype(np.uint8)
