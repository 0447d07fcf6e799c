"""Ground mesh, grass tufts and tall weeds.

Grass stays below the perception pipeline's ground cut (about 0.12 m) by construction; weeds
are the deliberate exception, because tall weeds seen as rows are a reported field failure.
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

SOIL_COLOUR = (115, 90, 65)
GRASSY_SOIL_COLOUR = (95, 105, 60)
GRASS_COLOURS = np.array([(70, 140, 50), (95, 150, 60), (120, 150, 70), (60, 120, 45)])
WEED_COLOURS = np.array([(80, 125, 45), (110, 135, 55)])
TUFT = tuft_template(3)
WEED = tuft_template(5)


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
    colours = _per_instance_colours(GRASS_COLOURS, count, len(TUFT[1]), rng)
    builder.add(vertices, triangles, Material.GRASS, colours, object_number)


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
    """Tall weeds in the driven lane and under its bounding rows, where mowers miss them."""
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
    colours = _per_instance_colours(WEED_COLOURS, count, len(WEED[1]), rng)
    builder.add(vertices, triangles, Material.WEED, colours, object_number)


def _per_instance_colours(
    palette: np.ndarray, count: int, triangles_each: int, rng: np.random.Generator
) -> np.ndarray:
    base = np.repeat(palette[rng.integers(0, len(palette), count)], triangles_each, axis=0)
    shade = rng.normal(1.0, 0.1, (len(base), 1))
    return np.clip(base * shade, 0, 255).astype(np.uint8)
