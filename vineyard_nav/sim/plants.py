"""Vines, trellis posts and the pergola roof: the geometry a row follower must see through.

A vine is a thin trunk, possibly leaning, plus a canopy of overlapping lumpy ellipsoids
(sim.canopy); fewer, smaller blobs at low density leave the holes through which a depth camera
sees the next row, which is what makes real vine walls hard to fit lines to. A leafless winter
vine has a cordon and canes instead of a canopy (sim.trellis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vineyard_nav.sim.canopy import CANOPY_COLOURS, ELLIPSOID, add_canopy, plant_canopies
from vineyard_nav.sim.centerline import Polyline
from vineyard_nav.sim.collision import Shape
from vineyard_nav.sim.meshes import (
    CYLINDER_SIDES,
    Material,
    MeshBuilder,
    cylinder_template,
    instance,
    rotation_z,
    rotation_z_to,
    vary_colour,
)
from vineyard_nav.sim.scenario import PergolaSettings, PlantSettings, PostSettings
from vineyard_nav.sim.terrain import Terrain
from vineyard_nav.sim.trellis import add_leafless_vine, add_wires

CYLINDER = cylinder_template(CYLINDER_SIDES)
TRUNK_COLOUR = (95, 70, 50)
POST_COLOUR = (120, 105, 85)
PERGOLA_CELL = 0.7
SUNK = 0.05
# A leaning trunk's collision circle sits where it crosses this height (a rover's bumper).
BUMPER_HEIGHT = 0.2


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
    """Place vines on every row, add their meshes, return their layout and collision shapes.

    Plant-to-plant variety (canopy shapes, trunk lean, winter wood) draws from a stream of its
    own spawned from rng, and so do the canopies of a varied or non-vsp row, so how much the
    vines vary never moves one (the uniform vsp row keeps drawing its canopies from rng, as it
    always has).
    """
    explicit_missing = set(settings.missing)
    plants: list[Plant] = []
    circles: list[tuple[float, float, float, Shape]] = []
    boxes: list[tuple[float, float, float, float, float, Shape]] = []
    variety_rng, own_canopy_rng = rng.spawn(2)
    plain = settings.variety.uniform_canopy and settings.trellis == "vsp"
    canopy_rng = rng if plain else own_canopy_rng
    leafless = settings.leafless
    trunk_top = leafless.cordon_height if leafless.enabled else settings.trunk_height
    trunk_top = max(trunk_top, pergola.height if pergola.enabled else 0.0)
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
        canopies = plant_canopies(settings, count, variety_rng)
        leans = _trunk_leans(settings.variety.trunk_lean_deg, count, variety_rng)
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
            foot = _add_trunk(builder, x, y, radius, trunk_top, leans[index], terrain,
                              object_number, rng)
            circles.append((*foot, radius, Shape(name, "trunk")))
            if leafless.enabled:
                cordon = add_leafless_vine(builder, x, y, heading, settings.spacing, leafless,
                                           terrain, object_number, variety_rng)
                boxes.append((*cordon, Shape(name, "cordon")))
                continue
            footprint = add_canopy(builder, x, y, heading, canopies[index], settings, terrain,
                                   object_number, canopy_rng, variety_rng)
            boxes.append((*footprint, Shape(name, "canopy")))
    return PlantGeometry(tuple(plants), circles, boxes)


def _trunk_leans(largest_deg: float, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, 2) tilt from vertical (uniform up to the largest) and azimuth, in radians."""
    if largest_deg <= 0.0:
        return np.zeros((count, 2))
    tilt = rng.uniform(0.0, math.radians(largest_deg), count)
    return np.stack([tilt, rng.uniform(0.0, 2.0 * math.pi, count)], axis=1)


def _add_trunk(
    builder: MeshBuilder,
    x: float,
    y: float,
    radius: float,
    height: float,
    lean: np.ndarray,
    terrain: Terrain,
    object_number: int,
    rng: np.random.Generator,
) -> tuple[float, float]:
    """Add a trunk whose top is at (x, y), where the vine is tied to its wire; a leaning trunk
    (lean: tilt, azimuth) stands with its foot displaced. Returns the plan-view position of
    the trunk at BUMPER_HEIGHT, where a rover would hit it."""
    base = float(terrain.height(x, y)) - SUNK
    # Two stacked, slightly offset segments make the trunk gnarled instead of a perfect rod.
    kink = rng.normal(0.0, 0.3 * radius, 2)
    lower = height * rng.uniform(0.4, 0.6)
    scales = np.array([[radius, radius, lower + SUNK], [radius * 0.9, radius * 0.9,
                                                          height - lower + 0.02]])
    tilt, azimuth = float(lean[0]), float(lean[1])
    if tilt == 0.0:
        translations = np.array([[x, y, base], [x + kink[0], y + kink[1], base + lower + SUNK]])
        rotations = rotation_z(np.zeros(2))
        foot = (float(x), float(y))
    else:
        # Lengths along the tilted axis stretch by 1 / cos(tilt) so the top keeps its height.
        axis = np.array([math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth),
                         math.cos(tilt)])
        stretch = 1.0 / axis[2]
        scales[:, 2] *= stretch
        start = np.array([x, y, base]) - (height + SUNK) * stretch * axis
        start[2] = base
        joint = start + (lower + SUNK) * stretch * axis + np.array([kink[0], kink[1], 0.0])
        translations = np.stack([start, joint])
        rotations = rotation_z_to(np.stack([axis, axis]))
        at_bumper = start + (BUMPER_HEIGHT + SUNK) * stretch * axis
        foot = (float(at_bumper[0]), float(at_bumper[1]))
    vertices, triangles = instance(CYLINDER, scales, rotations, translations)
    colours = vary_colour(TRUNK_COLOUR, len(triangles), 0.1, rng)
    builder.add(vertices, triangles, Material.TRUNK, colours, object_number)
    return foot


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
    """End posts just outside each row's first and last plant, plus optional line posts and
    the trellis wires strung between the end posts."""
    height = max(settings.height, pergola.height if pergola.enabled else 0.0)
    circles: list[tuple[float, float, float, Shape]] = []
    spans: dict[int, tuple[float, float]] = {}
    for row_index in sorted(rows):
        row = rows[row_index]
        row_length = row_length_on(row, centre, length)
        spans[row_index] = (-settings.end_post_gap, row_length + settings.end_post_gap)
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
    add_wires(builder, object_names, rows, spans, settings, terrain, rng)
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
