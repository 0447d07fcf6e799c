"""Numpy triangle-mesh primitives and a builder that tags every triangle.

The world is assembled from thousands of small primitives; building them as stacked numpy
arrays (one template, many affine copies) keeps world construction well under a second, and
tagging each triangle with material, colour and object id lets a ray hit be turned into a
coloured, labelled point with one array lookup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


class Material(IntEnum):
    """What a triangle is; also the per-point label the camera can return."""

    NONE = 0
    GROUND = 1
    GRASS = 2
    WEED = 3
    TRUNK = 4
    CANOPY = 5
    POST = 6
    PERGOLA = 7
    OBSTACLE = 8
    TARGET = 9
    CORDON = 10
    WIRE = 11


# Lidar intensity per material (0-255), roughly: foliage bright in NIR, soil darker, wood
# like the trunks, galvanised wire bright.
REFLECTIVITY = np.array([0, 25, 60, 55, 35, 70, 45, 65, 90, 120, 35, 100], dtype=np.float32)

NO_OBJECT = -1
CYLINDER_SIDES = 8


def ellipsoid_template(latitudes: int = 5, longitudes: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere (vertices, triangles) with few facets: blobs are small on screen."""
    vertices = [(0.0, 0.0, 1.0)]
    for i in range(1, latitudes):
        polar = math.pi * i / latitudes
        for j in range(longitudes):
            azimuth = 2.0 * math.pi * j / longitudes
            vertices.append(
                (math.sin(polar) * math.cos(azimuth), math.sin(polar) * math.sin(azimuth),
                 math.cos(polar))
            )
    vertices.append((0.0, 0.0, -1.0))
    bottom = len(vertices) - 1
    triangles = []
    for j in range(longitudes):
        triangles.append((0, 1 + j, 1 + (j + 1) % longitudes))
    for i in range(latitudes - 2):
        ring, next_ring = 1 + i * longitudes, 1 + (i + 1) * longitudes
        for j in range(longitudes):
            a, b = ring + j, ring + (j + 1) % longitudes
            c, d = next_ring + j, next_ring + (j + 1) % longitudes
            triangles += [(a, c, d), (a, d, b)]
    last = 1 + (latitudes - 2) * longitudes
    for j in range(longitudes):
        triangles.append((bottom, last + (j + 1) % longitudes, last + j))
    return np.array(vertices), np.array(triangles)


def cylinder_template(sides: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Unit cylinder: radius 1, z from 0 to 1, capped."""
    angles = 2.0 * math.pi * np.arange(sides) / sides
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    vertices = np.concatenate(
        [np.c_[ring, np.zeros(sides)], np.c_[ring, np.ones(sides)], [[0, 0, 0], [0, 0, 1]]]
    )
    triangles = []
    for j in range(sides):
        k = (j + 1) % sides
        triangles += [(j, k, sides + k), (j, sides + k, sides + j)]
        triangles += [(2 * sides, k, j), (2 * sides + 1, sides + j, sides + k)]
    return vertices, np.array(triangles)


def box_template() -> tuple[np.ndarray, np.ndarray]:
    """Unit cube centred on the origin (half extent 0.5)."""
    corners = np.array(
        [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
    )
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    triangles = []
    for a, b, c, d in faces:
        triangles += [(a, b, c), (a, c, d)]
    return corners, np.array(triangles)


def tuft_template(blades: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A grass tuft: thin triangles fanned around the z axis, base width 1, height 1."""
    vertices, triangles = [], []
    for blade in range(blades):
        angle = math.pi * blade / blades
        direction = np.array([math.cos(angle), math.sin(angle), 0.0]) * 0.5
        lean = np.array([-math.sin(angle), math.cos(angle), 0.0]) * 0.25 * (-1) ** blade
        base = len(vertices)
        vertices += [-direction, direction, lean + np.array([0.0, 0.0, 1.0])]
        triangles.append((base, base + 1, base + 2))
    return np.array(vertices), np.array(triangles)


def rotation_z(yaw: np.ndarray) -> np.ndarray:
    """Stack of rotations about z, shape (..., 3, 3)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    cos, sin = np.cos(yaw), np.sin(yaw)
    zero, one = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack(
        [np.stack([cos, -sin, zero], -1), np.stack([sin, cos, zero], -1),
         np.stack([zero, zero, one], -1)],
        axis=-2,
    )


def rotation_z_to(directions: np.ndarray) -> np.ndarray:
    """Stack of rotations (K, 3, 3) taking +z to each unit direction (K, 3), by Rodrigues'
    formula about z x d; a template built along z (cylinders) then points along d."""
    directions = np.asarray(directions, dtype=np.float64)
    directions = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    axis_x, axis_y, cosine = -directions[:, 1], directions[:, 0], directions[:, 2]
    zero = np.zeros_like(cosine)
    skew = np.stack(
        [np.stack([zero, zero, axis_y], -1), np.stack([zero, zero, -axis_x], -1),
         np.stack([-axis_y, axis_x, zero], -1)],
        axis=-2,
    )
    # 1 / (1 + cos) blows up for d = -z; no template here ever points straight down.
    factor = 1.0 / np.maximum(1.0 + cosine, 1e-9)
    return np.eye(3)[None] + skew + (skew @ skew) * factor[:, None, None]


def segments(
    template: tuple[np.ndarray, np.ndarray], starts: np.ndarray, ends: np.ndarray,
    radii: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Copies of a unit z template (a cylinder) stretched from each start to each end point."""
    starts, ends = np.asarray(starts, dtype=np.float64), np.asarray(ends, dtype=np.float64)
    axis = ends - starts
    lengths = np.linalg.norm(axis, axis=1)
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), lengths.shape)
    scale = np.stack([radii, radii, lengths], axis=1)
    return instance(template, scale, rotation_z_to(axis), starts)


def instance(
    template: tuple[np.ndarray, np.ndarray],
    scale: np.ndarray,
    rotation: np.ndarray,
    translation: np.ndarray,
    vertex_jitter: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Copies of a template: v' = R (s * v * jitter) + t, for K instances at once."""
    vertices, triangles = template
    count = len(translation)
    local = np.broadcast_to(vertices, (count, *vertices.shape)) * np.asarray(scale)[:, None, :]
    if vertex_jitter is not None:
        local = local * vertex_jitter[..., None]
    placed = np.einsum("kij,kvj->kvi", rotation, local) + np.asarray(translation)[:, None, :]
    offsets = (np.arange(count) * len(vertices))[:, None, None]
    return placed.reshape(-1, 3), (triangles[None] + offsets).reshape(-1, 3)


@dataclass
class MeshBuilder:
    """Accumulates tagged triangle batches; one builder becomes one ray-casting geometry."""

    vertices: list[np.ndarray] = field(default_factory=list)
    triangles: list[np.ndarray] = field(default_factory=list)
    colours: list[np.ndarray] = field(default_factory=list)
    materials: list[np.ndarray] = field(default_factory=list)
    objects: list[np.ndarray] = field(default_factory=list)
    vertex_count: int = 0

    def add(
        self,
        vertices: np.ndarray,
        triangles: np.ndarray,
        material: Material,
        colours: np.ndarray,
        objects: np.ndarray | int = NO_OBJECT,
    ) -> None:
        """Colours and objects are per triangle, or one value broadcast to all triangles."""
        if len(triangles) == 0:
            return
        self.vertices.append(np.asarray(vertices, dtype=np.float32))
        self.triangles.append(np.asarray(triangles, dtype=np.int64) + self.vertex_count)
        self.vertex_count += len(vertices)
        count = len(triangles)
        self.colours.append(np.broadcast_to(np.asarray(colours, np.uint8), (count, 3)))
        self.materials.append(np.full(count, int(material), dtype=np.uint8))
        self.objects.append(np.broadcast_to(np.asarray(objects, np.int32), (count,)))

    def is_empty(self) -> bool:
        return not self.triangles

    def arrays(self) -> tuple[np.ndarray, ...]:
        """(vertices float32, triangles uint32, colours uint8, materials uint8, objects int32)."""
        return (
            np.ascontiguousarray(np.concatenate(self.vertices)),
            np.ascontiguousarray(np.concatenate(self.triangles).astype(np.uint32)),
            np.concatenate(self.colours),
            np.concatenate(self.materials),
            np.concatenate(self.objects),
        )


def vary_colour(
    base: tuple[int, int, int] | np.ndarray, count: int, spread: float, rng: np.random.Generator
) -> np.ndarray:
    """Per-triangle colour variation so surfaces are not flat-shaded single colours."""
    shade = rng.normal(1.0, spread, (count, 1))
    return np.clip(np.asarray(base, float)[None] * shade, 0, 255).astype(np.uint8)
