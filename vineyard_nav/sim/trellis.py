"""Vine wood and trellis wires: what a winter vineyard shows once the leaves have fallen.

Without a canopy, a row is a line of thin trunks joined by a cordon on its wire, with a few
canes rising from it and the trellis wires above: a sparse, mostly sub-pixel structure that a
row follower tuned on foliage walls has to find in a depth image.
"""

from __future__ import annotations

import math

import numpy as np

from vineyard_nav.sim.centerline import Polyline
from vineyard_nav.sim.meshes import (
    CYLINDER_SIDES,
    Material,
    MeshBuilder,
    cylinder_template,
    segments,
    vary_colour,
)
from vineyard_nav.sim.scenario import PostSettings
from vineyard_nav.sim.terrain import Terrain
from vineyard_nav.sim.variety import LeaflessSettings

CYLINDER = cylinder_template(CYLINDER_SIDES)
THIN_CYLINDER = cylinder_template(4)
CORDON_COLOUR = (100, 75, 55)
CANE_COLOUR = (150, 110, 70)
WIRE_COLOUR = (165, 165, 160)
WIRE_STEP = 1.0
# Cordons join their neighbours' over most of the plant spacing, leaving a small gap.
ARM_SHARE = 0.47
CANE_MAX_TILT = math.radians(35.0)


def add_leafless_vine(
    builder: MeshBuilder,
    x: float,
    y: float,
    heading: float,
    spacing: float,
    settings: LeaflessSettings,
    terrain: Terrain,
    object_number: int,
    rng: np.random.Generator,
) -> tuple[float, float, float, float, float]:
    """Cordon arms and canes of one winter vine; returns the cordon's plan-view box
    (x, y, half length, half width, yaw).

    The cordon is two arms along the row from the trunk top; canes start at random points on
    the arms and rise, tilted up to CANE_MAX_TILT from vertical. The cordon counts as solid:
    at about a metre it stops a rover's sensor mast, so a rover cannot slip under it between
    two trunks.
    """
    height = float(terrain.height(x, y)) + settings.cordon_height
    direction = np.array([math.cos(heading), math.sin(heading), 0.0])
    reach = ARM_SHARE * spacing * rng.uniform(0.85, 1.0, 2)
    centre = np.array([x, y, height])
    arm_ends = np.stack([centre + reach[0] * direction, centre - reach[1] * direction])
    vertices, triangles = segments(CYLINDER, np.stack([centre, centre]), arm_ends,
                                   settings.cordon_radius * rng.uniform(0.8, 1.1, 2))
    builder.add(vertices, triangles, Material.CORDON,
                vary_colour(CORDON_COLOUR, len(triangles), 0.1, rng), object_number)
    canes = settings.canes_per_plant
    if canes > 0:
        position = rng.uniform(-reach[1], reach[0], canes)
        starts = centre + position[:, None] * direction
        tilt = rng.uniform(0.0, CANE_MAX_TILT, canes)
        azimuth = rng.uniform(0.0, 2.0 * math.pi, canes)
        lengths = settings.cane_length * rng.uniform(0.6, 1.4, canes)
        rise = np.stack([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth),
                         np.cos(tilt)], axis=1)
        vertices, triangles = segments(THIN_CYLINDER, starts, starts + lengths[:, None] * rise,
                                       settings.cane_radius * rng.uniform(0.7, 1.2, canes))
        builder.add(vertices, triangles, Material.CORDON,
                    vary_colour(CANE_COLOUR, len(triangles), 0.1, rng), object_number)
    middle = 0.5 * (reach[0] - reach[1])
    return (x + middle * direction[0], y + middle * direction[1], 0.5 * float(reach.sum()),
            settings.cordon_radius, heading)


def add_wires(
    builder: MeshBuilder,
    object_names: list[str],
    rows: dict[int, Polyline],
    spans: dict[int, tuple[float, float]],
    settings: PostSettings,
    terrain: Terrain,
    rng: np.random.Generator,
) -> None:
    """Trellis wires along every row between its end posts (spans: along-row start and end),
    at each wire height above the local ground, as straight pieces about WIRE_STEP long."""
    if not settings.wire_heights:
        return
    object_number = len(object_names)
    object_names.append("wires")
    heights = np.asarray(settings.wire_heights, dtype=np.float64)
    for row_index in sorted(rows):
        start, end = spans[row_index]
        pieces = max(1, math.ceil((end - start) / WIRE_STEP))
        along = np.linspace(start, end, pieces + 1)
        points = rows[row_index].point_at(along)
        ground = terrain.height(points[:, 0], points[:, 1])
        chain = np.concatenate([
            np.c_[points, ground + height] for height in heights
        ])
        first = np.concatenate([np.arange(pieces) + k * (pieces + 1) for k in range(len(heights))])
        vertices, triangles = segments(THIN_CYLINDER, chain[first], chain[first + 1],
                                       settings.wire_radius)
        builder.add(vertices, triangles, Material.WIRE,
                    vary_colour(WIRE_COLOUR, len(triangles), 0.05, rng), object_number)
