"""Static obstacles in the lane and target objects (fruit boxes) beside it.

Both are placed in row coordinates (along, lateral) so a scenario stays meaningful on curved
rows; each keeps its id so the evaluator can tell which one was hit or approached.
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
    instance,
    rotation_z,
    vary_colour,
)
from vineyard_nav.sim.scenario import (
    ObstacleSettings,
    PlantSettings,
    TargetSettings,
)
from vineyard_nav.sim.scenario_sections import parse_colour
from vineyard_nav.sim.terrain import Terrain

BOX = box_template()
CYLINDER = cylinder_template(CYLINDER_SIDES)
TARGET_CLEARANCE = 0.05


@dataclass(frozen=True)
class PlacedObject:
    """An obstacle or target in the world: base position on the ground, heading, size."""

    object_id: str
    kind: str
    x: float
    y: float
    z: float
    yaw: float
    size: tuple[float, float, float]
    colour: tuple[int, int, int]
    along: float
    lateral: float
    side: str | None = None

    @property
    def centre(self) -> np.ndarray:
        """Geometric centre in the world (what a detector should report)."""
        return np.array([self.x, self.y, self.z + 0.5 * self.size[2]])


def default_target_lateral(target: TargetSettings, spacing: float, plants: PlantSettings) -> float:
    """At the foot of the vines on the target's side: the box's outer face just short of the
    trunk line, so it sits half under the canopy, stays visible below it and leaves the lane
    passable, as fruit boxes are set down during a harvest."""
    sign = 1.0 if target.side == "left" else -1.0
    outer_limit = 0.5 * spacing - plants.trunk_radius - TARGET_CLEARANCE
    return sign * max(0.0, outer_limit - 0.5 * target.size[1])


def add_obstacle(
    builder: MeshBuilder,
    object_names: list[str],
    centre: Polyline,
    settings: ObstacleSettings,
    terrain: Terrain,
    rng: np.random.Generator,
) -> tuple[PlacedObject, tuple]:
    """Mesh plus collision shape: ('circle', ...) for posts, ('box', ...) for boxes."""
    placed = _place(centre, settings.id, settings.kind, settings.along, settings.lateral,
                    settings.size, math.radians(settings.yaw_deg), settings.colour, terrain)
    shape = Shape(settings.id, settings.kind)
    if settings.kind == "post":
        radius = 0.5 * settings.size[0]
        _add_mesh(builder, object_names, placed, Material.OBSTACLE, rng, cylinder_radius=radius)
        return placed, ("circle", (placed.x, placed.y, radius, shape))
    _add_mesh(builder, object_names, placed, Material.OBSTACLE, rng)
    return placed, ("box", _box_shape(placed, shape))


def add_target(
    builder: MeshBuilder,
    object_names: list[str],
    centre: Polyline,
    settings: TargetSettings,
    spacing: float,
    plants: PlantSettings,
    terrain: Terrain,
    rng: np.random.Generator,
) -> tuple[PlacedObject, tuple]:
    lateral = settings.lateral
    if lateral is None:
        lateral = default_target_lateral(settings, spacing, plants)
    placed = _place(centre, settings.id, "target", settings.along, lateral, settings.size, 0.0,
                    settings.colour, terrain, side=settings.side)
    _add_mesh(builder, object_names, placed, Material.TARGET, rng)
    return placed, ("box", _box_shape(placed, Shape(settings.id, "target")))


def _place(
    centre: Polyline,
    object_id: str,
    kind: str,
    along: float,
    lateral: float,
    size: tuple[float, float, float],
    yaw_offset: float,
    colour: str,
    terrain: Terrain,
    side: str | None = None,
) -> PlacedObject:
    heading = float(centre.heading_at(along))
    x, y = centre.point_at(along) + lateral * centre.normal_at(along)
    # Rest on the lowest ground under the footprint so nothing floats on a slope.
    half = 0.5 * max(size[0], size[1])
    corners_x = x + np.array([-half, half, -half, half])
    corners_y = y + np.array([-half, -half, half, half])
    z = float(np.min(terrain.height(corners_x, corners_y)))
    return PlacedObject(object_id, kind, float(x), float(y), z, heading + yaw_offset,
                        tuple(size), parse_colour(colour), along, lateral, side)


def _add_mesh(
    builder: MeshBuilder,
    object_names: list[str],
    placed: PlacedObject,
    material: Material,
    rng: np.random.Generator,
    cylinder_radius: float | None = None,
) -> None:
    object_number = len(object_names)
    object_names.append(placed.object_id)
    if cylinder_radius is None:
        scale = np.array([placed.size])
        translation = np.array([[placed.x, placed.y, placed.z + 0.5 * placed.size[2]]])
        template = BOX
    else:
        scale = np.array([[cylinder_radius, cylinder_radius, placed.size[2]]])
        translation = np.array([[placed.x, placed.y, placed.z]])
        template = CYLINDER
    vertices, triangles = instance(template, scale, rotation_z(np.array([placed.yaw])),
                                   translation)
    colours = vary_colour(placed.colour, len(triangles), 0.05, rng)
    builder.add(vertices, triangles, material, colours, object_number)


def _box_shape(placed: PlacedObject, shape: Shape) -> tuple:
    return (placed.x, placed.y, 0.5 * placed.size[0], 0.5 * placed.size[1], placed.yaw, shape)
