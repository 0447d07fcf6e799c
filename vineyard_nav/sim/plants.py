"""Vines, trellis posts and the pergola roof: the geometry a row follower must see through.

A vine is a thin trunk plus a canopy of overlapping lumpy ellipsoids; fewer, smaller blobs at
low density leave the holes through which a depth camera sees the next row, which is what
makes real vine walls hard to fit lines to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vineyard_nav.sim.centerline import Polyline
from vineyard_nav.sim.collision import Shape
from vineyard_nav.sim.meshes import (
    CYLINDER_SIDES,
    Material,
    MeshBuilder,
    cylinder_template,
    ellipsoid_template,
    instance,
    rotation_z,
    vary_colour,
)
from vineyard_nav.sim.scenario import PergolaSettings, PlantSettings, PostSettings
from vineyard_nav.sim.terrain import Terrain

ELLIPSOID = ellipsoid_template()
CYLINDER = cylinder_template(CYLINDER_SIDES)
TRUNK_COLOUR = (95, 70, 50)
POST_COLOUR = (120, 105, 85)
CANOPY_COLOURS = np.array([(55, 110, 35), (75, 130, 40), (45, 95, 30), (90, 140, 55)])
PERGOLA_CELL = 0.7
CANOPY_CELL_LENGTH = 0.4
CANOPY_CELL_HEIGHT = 0.33
SUNK = 0.05
# The solid part of a blob for collisions: its outer shell is a few leaves a rover brushes.
CANOPY_COLLISION_FRACTION = 0.6


@dataclass(frozen=True)
class Plant:
    """One present vine: where its trunk stands and how its canopy extends in plan view."""

    object_id: str
    row: int
    index: int
    x: float
    y: float
    along: float
    heading: float


@dataclass(frozen=True)
class PlantGeometry:
    plants: tuple[Plant, ...]
    circles: list[tuple[float, float, float, Shape]]
    boxes: list[tuple[float, float, float, float, float, Shape]]


def row_length_on(row: Polyline, centre: Polyline, length: float) -> float:
    """Arc length of a plant row between the feet of centre-line s = 0 and s = length."""
    end_index = int(np.argmin(np.abs(centre.arc_length - length)))
    return float(row.arc_length[end_index])


def add_plants(
    builder: MeshBuilder,
    object_names: list[str],
    rows: dict[int, Polyline],
    centre: Polyline,
    length: float,
    settings: PlantSettings,
    pergola: PergolaSettings,
    terrain: Terrain,
    rng: np.random.Generator,
) -> PlantGeometry:
    """Place vines on every row, add their meshes, return their layout and collision shapes."""
    explicit_missing = set(settings.missing)
    plants: list[Plant] = []
    circles: list[tuple[float, float, float, Shape]] = []
    boxes: list[tuple[float, float, float, float, float, Shape]] = []
    trunk_top = max(settings.trunk_height, pergola.height if pergola.enabled else 0.0)
    for row_index in sorted(rows):
        row = rows[row_index]
        row_length = row_length_on(row, centre, length)
        count = math.floor(row_length / settings.spacing + 1e-9) + 1
        along = np.arange(count) * settings.spacing
        along = along + np.clip(
            rng.normal(0.0, settings.jitter, count), -2 * settings.jitter, 2 * settings.jitter
        )
        lateral_jitter = rng.normal(0.0, 0.25 * settings.jitter, count)
        random_missing = rng.random(count) < settings.missing_fraction
        for index in range(count):
            if random_missing[index] or (row_index, index) in explicit_missing:
                continue
            heading = float(row.heading_at(along[index]))
            normal = np.array([-math.sin(heading), math.cos(heading)])
            x, y = row.point_at(along[index]) + lateral_jitter[index] * normal
            name = f"plant_{row_index:+d}_{index:03d}"
            object_number = len(object_names)
            object_names.append(name)
            plants.append(Plant(name, row_index, index, float(x), float(y), float(along[index]),
                                heading))
            radius = settings.trunk_radius * rng.uniform(0.8, 1.2)
            _add_trunk(builder, x, y, radius, trunk_top, terrain, object_number, rng)
            circles.append((float(x), float(y), radius, Shape(name, "trunk")))
            footprint = _add_canopy(
                builder, x, y, heading, settings, terrain, object_number, rng
            )
            boxes.append((*footprint, Shape(name, "canopy")))
    return PlantGeometry(tuple(plants), circles, boxes)


def _add_trunk(
    builder: MeshBuilder,
    x: float,
    y: float,
    radius: float,
    height: float,
    terrain: Terrain,
    object_number: int,
    rng: np.random.Generator,
) -> None:
    base = float(terrain.height(x, y)) - SUNK
    # Two stacked, slightly offset segments make the trunk gnarled instead of a perfect rod.
    kink = rng.normal(0.0, 0.3 * radius, 2)
    lower = height * rng.uniform(0.4, 0.6)
    scales = np.array([[radius, radius, lower + SUNK], [radius * 0.9, radius * 0.9,
                                                          height - lower + 0.02]])
    translations = np.array([[x, y, base], [x + kink[0], y + kink[1], base + lower + SUNK]])
    vertices, triangles = instance(CYLINDER, scales, rotation_z(np.zeros(2)), translations)
    colours = vary_colour(TRUNK_COLOUR, len(triangles), 0.1, rng)
    builder.add(vertices, triangles, Material.TRUNK, colours, object_number)


def _add_canopy(
    builder: MeshBuilder,
    x: float,
    y: float,
    heading: float,
    settings: PlantSettings,
    terrain: Terrain,
    object_number: int,
    rng: np.random.Generator,
) -> tuple[float, float, float, float, float]:
    """A hedge-like foliage wall over the plant's stretch of row; returns its solid
    plan-view footprint box.

    Blobs sit on a jittered grid (cells along the row x layers up the canopy band) so the wall
    is continuous like a trained vertical shoot position canopy; each cell is filled with
    probability rising with density, and a few shoots stick out into the lane, so the inner
    edge is ragged and low density leaves see-through holes.
    """
    density = settings.canopy_density
    band_bottom, band_top = settings.canopy_bottom, settings.canopy_top
    columns = max(2, round(settings.spacing / CANOPY_CELL_LENGTH))
    layers = max(2, round((band_top - band_bottom) / CANOPY_CELL_HEIGHT))
    cell_length = settings.spacing / columns
    cell_height = (band_top - band_bottom) / layers
    column, layer = (g.ravel() for g in np.meshgrid(np.arange(columns), np.arange(layers)))
    filled = rng.random(len(column)) < 0.3 + 0.7 * density
    filled[rng.integers(0, len(column))] = True
    column, layer = column[filled], layer[filled]
    shoots = rng.poisson(1.5 * density + 0.5)
    count = len(column) + shoots
    along = np.concatenate([
        (column + 0.5) * cell_length - 0.5 * settings.spacing
        + rng.uniform(-0.3, 0.3, len(column)) * cell_length,
        rng.uniform(-0.5, 0.5, shoots) * settings.spacing,
    ])
    height = np.concatenate([
        band_bottom + (layer + 0.5) * cell_height + rng.uniform(-0.3, 0.3, len(column))
        * cell_height,
        rng.uniform(band_bottom + 0.3 * cell_height, band_top - 0.3 * cell_height, shoots),
    ])
    size = 0.75 + 0.25 * density
    half_along = rng.uniform(0.55, 0.85, count) * cell_length * size
    half_height = rng.uniform(0.5, 0.8, count) * cell_height * size
    half_across = rng.uniform(0.35, 0.5, count) * settings.canopy_width
    across = rng.normal(0.0, 0.08 * settings.canopy_width, count)
    shoot_side = rng.choice([-1.0, 1.0], shoots)
    across[len(column):] = shoot_side * rng.uniform(0.2, 0.35, shoots) * settings.canopy_width
    cos_h, sin_h = math.cos(heading), math.sin(heading)
    centre_x = x + along * cos_h - across * sin_h
    centre_y = y + along * sin_h + across * cos_h
    ground = float(terrain.height(x, y))
    translations = np.stack([centre_x, centre_y, ground + height], axis=1)
    scales = np.stack([half_along, half_across, half_height], axis=1)
    yaws = heading + rng.uniform(-0.3, 0.3, count)
    jitter = rng.uniform(0.75, 1.25, (count, len(ELLIPSOID[0])))
    vertices, triangles = instance(ELLIPSOID, scales, rotation_z(yaws), translations, jitter)
    base_colours = CANOPY_COLOURS[rng.integers(0, len(CANOPY_COLOURS), count)]
    per_triangle = np.repeat(base_colours, len(ELLIPSOID[1]), axis=0)
    colours = np.clip(
        per_triangle * rng.normal(1.0, 0.12, (len(triangles), 1)), 0, 255
    ).astype(np.uint8)
    builder.add(vertices, triangles, Material.CANOPY, colours, object_number)
    # Shoots are a few soft leaves a rover brushes aside: only the wall counts as solid.
    wall = slice(0, len(column))
    solid = CANOPY_COLLISION_FRACTION
    along_min = float(np.min(along[wall] - solid * half_along[wall]))
    along_max = float(np.max(along[wall] + solid * half_along[wall]))
    across_min = float(np.min(across[wall] - solid * half_across[wall]))
    across_max = float(np.max(across[wall] + solid * half_across[wall]))
    middle_along, middle_across = 0.5 * (along_min + along_max), 0.5 * (across_min + across_max)
    return (
        x + middle_along * cos_h - middle_across * sin_h,
        y + middle_along * sin_h + middle_across * cos_h,
        0.5 * (along_max - along_min),
        0.5 * (across_max - across_min),
        heading,
    )


def add_posts(
    builder: MeshBuilder,
    object_names: list[str],
    rows: dict[int, Polyline],
    centre: Polyline,
    length: float,
    plants: PlantSettings,
    settings: PostSettings,
    pergola: PergolaSettings,
    terrain: Terrain,
    rng: np.random.Generator,
) -> list[tuple[float, float, float, Shape]]:
    """End posts just outside each row's first and last plant, plus optional line posts."""
    height = max(settings.height, pergola.height if pergola.enabled else 0.0)
    circles: list[tuple[float, float, float, Shape]] = []
    for row_index in sorted(rows):
        row = rows[row_index]
        row_length = row_length_on(row, centre, length)
        positions: list[tuple[str, float]] = []
        if settings.end_posts:
            positions += [("start", -settings.end_post_gap),
                          ("end", row_length + settings.end_post_gap)]
        if settings.line_post_every > 0:
            count = math.floor(row_length / plants.spacing + 1e-9) + 1
            for index in range(settings.line_post_every - 1, count - 1, settings.line_post_every):
                positions.append((f"line_{index:03d}", (index + 0.5) * plants.spacing))
        for label, along in positions:
            x, y = row.point_at(along)
            name = f"post_{row_index:+d}_{label}"
            object_number = len(object_names)
            object_names.append(name)
            base = float(terrain.height(x, y)) - SUNK
            vertices, triangles = instance(
                CYLINDER,
                np.array([[settings.radius, settings.radius, height + SUNK]]),
                rotation_z(np.zeros(1)),
                np.array([[x, y, base]]),
            )
            colours = vary_colour(POST_COLOUR, len(triangles), 0.08, rng)
            builder.add(vertices, triangles, Material.POST, colours, object_number)
            circles.append((float(x), float(y), settings.radius, Shape(name, "post")))
    return circles


def add_pergola(
    builder: MeshBuilder,
    object_names: list[str],
    centre: Polyline,
    lateral_extent: float,
    length: float,
    settings: PergolaSettings,
    terrain: Terrain,
    rng: np.random.Generator,
) -> None:
    """A foliage roof: flattened blobs on a jittered grid over all rows, density = coverage."""
    along = np.arange(-1.0, length + 1.0, PERGOLA_CELL)
    across = np.arange(-lateral_extent, lateral_extent + 1e-9, PERGOLA_CELL)
    grid_along, grid_across = (g.ravel() for g in np.meshgrid(along, across, indexing="ij"))
    keep = rng.random(len(grid_along)) < settings.density
    grid_along = grid_along[keep] + rng.uniform(-0.2, 0.2, int(keep.sum()))
    grid_across = grid_across[keep] + rng.uniform(-0.2, 0.2, int(keep.sum()))
    count = len(grid_along)
    if count == 0:
        return
    object_number = len(object_names)
    object_names.append("pergola")
    points = centre.point_at(grid_along) + grid_across[:, None] * centre.normal_at(grid_along)
    ground = terrain.height(points[:, 0], points[:, 1])
    heights = ground + settings.height + rng.uniform(0.0, 0.5, count) * settings.thickness
    scales = np.stack(
        [rng.uniform(0.4, 0.6, count), rng.uniform(0.4, 0.6, count),
         np.full(count, 0.5 * settings.thickness) * rng.uniform(0.6, 1.0, count)],
        axis=1,
    )
    jitter = rng.uniform(0.8, 1.2, (count, len(ELLIPSOID[0])))
    vertices, triangles = instance(
        ELLIPSOID, scales, rotation_z(rng.uniform(0, math.pi, count)),
        np.c_[points, heights], jitter,
    )
    base_colours = CANOPY_COLOURS[rng.integers(0, len(CANOPY_COLOURS), count)]
    colours = np.clip(
        np.repeat(base_colours, len(ELLIPSOID[1]), axis=0)
        * rng.normal(0.9, 0.12, (len(triangles), 1)), 0, 255,
    ).astype(np.uint8)
    builder.add(vertices, triangles, Material.PERGOLA, colours, object_number)
