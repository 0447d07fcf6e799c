"""What bounds a headland: a hedge or a fence across the block, past the row ends.

A headland turn is planned in the open ground between the row ends and whatever closes the
field; a hedge (a dense green wall a depth camera sees as a solid surface) or a fence (posts
and thin wires it mostly does not) is what the turn must not touch. Both stand on a straight
line square to the rows' direction at their end, across the whole block.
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
    box_template,
    cylinder_template,
    ellipsoid_template,
    instance,
    rotation_z,
    vary_colour,
)
from vineyard_nav.sim.terrain import Terrain

ELLIPSOID = ellipsoid_template()
CYLINDER = cylinder_template(CYLINDER_SIDES)
BOX = box_template()
HEDGE_COLOURS = np.array([(35, 80, 30), (45, 95, 35), (30, 70, 28), (55, 100, 40)])
HEDGE_THICKNESS = 0.8
HEDGE_CELL = 0.35
HEDGE_LAYER = 0.3
HEDGE_SEGMENT = 1.0
FENCE_HEIGHT = 1.2
FENCE_POST_SPACING = 2.5
FENCE_POST_RADIUS = 0.04
FENCE_WIRE_HEIGHTS = (0.35, 0.75, 1.15)
FENCE_WIRE_THICKNESS = 0.005
FENCE_POST_COLOUR = (110, 95, 75)
FENCE_WIRE_COLOUR = (150, 150, 155)
SUNK = 0.05

Circle = tuple[float, float, float, Shape]
Box = tuple[float, float, float, float, float, Shape]


@dataclass(frozen=True, eq=False)
class HeadlandBoundary:
    """A hedge or a fence: its id, kind, the centre-line arc length it stands at, and the two
    ends of its line in the world."""

    object_id: str
    kind: str
    along: float
    start: np.ndarray
    end: np.ndarray

    def distance(self, x: float, y: float) -> float:
        """Plan-view distance from a point to the boundary's line segment."""
        segment = self.end - self.start
        point = np.array([x, y]) - self.start
        fraction = np.clip(point @ segment / (segment @ segment), 0.0, 1.0)
        return float(np.linalg.norm(point - fraction * segment))


def boundary_line(centre: Polyline, along: float, lateral: tuple[float, float]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Ends of the line square to the centre line at `along`, from lateral[0] to lateral[1]."""
    point, normal = centre.point_at(along), centre.normal_at(along)
    return point + lateral[0] * normal, point + lateral[1] * normal


def add_boundary(
    builder: MeshBuilder,
    object_names: list[str],
    kind: str,
    object_id: str,
    along: float,
    centre: Polyline,
    lateral: tuple[float, float],
    hedge_height: float,
    terrain: Terrain,
    rng: np.random.Generator,
) -> tuple[HeadlandBoundary, list[Circle], list[Box]]:
    """Mesh and collision shapes of one boundary; kind is 'hedge' or 'fence'."""
    start, end = boundary_line(centre, along, lateral)
    boundary = HeadlandBoundary(object_id, kind, along, start, end)
    object_number = len(object_names)
    object_names.append(object_id)
    if kind == "hedge":
        boxes = _add_hedge(builder, boundary, hedge_height, terrain, object_number, rng)
        return boundary, [], boxes
    if kind == "fence":
        return (boundary, *_add_fence(builder, boundary, terrain, object_number, rng))
    raise ValueError(f"unknown headland boundary {kind!r}")


def _line(boundary: HeadlandBoundary) -> tuple[np.ndarray, float, float]:
    """Unit direction, length and heading of the boundary line."""
    segment = boundary.end - boundary.start
    length = float(np.linalg.norm(segment))
    return segment / length, length, math.atan2(segment[1], segment[0])


def _add_hedge(builder: MeshBuilder, boundary: HeadlandBoundary, height: float,
               terrain: Terrain, object_number: int, rng: np.random.Generator) -> list[Box]:
    """Overlapping foliage blobs on a grid along the line, every cell filled: no gaps."""
    direction, length, heading = _line(boundary)
    columns = max(2, math.ceil(length / HEDGE_CELL))
    layers = max(2, math.ceil(height / HEDGE_LAYER))
    column, layer = (g.ravel() for g in np.meshgrid(np.arange(columns), np.arange(layers)))
    count = len(column)
    along = (column + 0.5) / columns * length + rng.uniform(-0.15, 0.15, count) * HEDGE_CELL
    cell_height = height / layers
    rise = (layer + 0.5) * cell_height + rng.uniform(-0.1, 0.1, count) * cell_height
    normal = np.array([-direction[1], direction[0]])
    across = rng.normal(0.0, 0.05, count)
    points = boundary.start + along[:, None] * direction + across[:, None] * normal
    ground = terrain.height(points[:, 0], points[:, 1])
    scales = np.stack([rng.uniform(0.9, 1.2, count) * HEDGE_CELL,
                       rng.uniform(0.4, 0.55, count) * HEDGE_THICKNESS,
                       rng.uniform(0.9, 1.2, count) * cell_height], axis=1)
    # The top layer is trimmed flat at the hedge height, the bottom reaches into the ground.
    top = rise + scales[:, 2] > height
    scales[top, 2] = np.maximum(height - rise[top], 0.05)
    jitter = rng.uniform(0.9, 1.1, (count, len(ELLIPSOID[0])))
    vertices, triangles = instance(ELLIPSOID, scales, rotation_z(heading + rng.uniform(
        -0.2, 0.2, count)), np.c_[points, ground + rise], jitter)
    base = HEDGE_COLOURS[rng.integers(0, len(HEDGE_COLOURS), count)]
    colours = np.clip(np.repeat(base, len(ELLIPSOID[1]), axis=0)
                      * rng.normal(1.0, 0.1, (len(triangles), 1)), 0, 255).astype(np.uint8)
    builder.add(vertices, triangles, Material.HEDGE, colours, object_number)
    segments = max(1, math.ceil(length / HEDGE_SEGMENT))
    half = 0.5 * length / segments
    shape = Shape(boundary.object_id, "hedge")
    return [(*(boundary.start + (2 * index + 1) * half * direction), half,
             0.5 * HEDGE_THICKNESS, heading, shape) for index in range(segments)]


def _add_fence(builder: MeshBuilder, boundary: HeadlandBoundary, terrain: Terrain,
               object_number: int, rng: np.random.Generator) -> tuple[list[Circle], list[Box]]:
    """Posts at a fixed spacing joined by three wires."""
    direction, length, heading = _line(boundary)
    spans = max(1, math.ceil(length / FENCE_POST_SPACING))
    positions = np.linspace(0.0, length, spans + 1)
    posts = boundary.start + positions[:, None] * direction
    ground = terrain.height(posts[:, 0], posts[:, 1])
    count = len(posts)
    vertices, triangles = instance(
        CYLINDER, np.tile([FENCE_POST_RADIUS, FENCE_POST_RADIUS, FENCE_HEIGHT + SUNK],
                          (count, 1)),
        rotation_z(np.zeros(count)), np.c_[posts, ground - SUNK])
    builder.add(vertices, triangles, Material.FENCE,
                vary_colour(FENCE_POST_COLOUR, len(triangles), 0.08, rng), object_number)
    middles = 0.5 * (posts[1:] + posts[:-1])
    middle_ground = 0.5 * (ground[1:] + ground[:-1])
    span = length / spans
    for wire_height in FENCE_WIRE_HEIGHTS:
        scale = np.tile([span, FENCE_WIRE_THICKNESS, FENCE_WIRE_THICKNESS], (spans, 1))
        vertices, triangles = instance(BOX, scale, rotation_z(np.full(spans, heading)),
                                       np.c_[middles, middle_ground + wire_height])
        builder.add(vertices, triangles, Material.FENCE,
                    vary_colour(FENCE_WIRE_COLOUR, len(triangles), 0.05, rng), object_number)
    shape = Shape(boundary.object_id, "fence")
    circles = [(float(x), float(y), FENCE_POST_RADIUS, shape) for x, y in posts]
    wires = [(float(x), float(y), 0.5 * span, 0.01, heading, shape) for x, y in middles]
    return circles, wires
