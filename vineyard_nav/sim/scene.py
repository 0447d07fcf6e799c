"""One Open3D ray-casting scene whose triangles carry material, colour and object tags.

Sensors only need "what does this ray hit": keeping that behind two calls (cast, tags) lets a
camera render a full vineyard or a single test wall with the same code.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import open3d as o3d

from vineyard_nav.sim.meshes import MeshBuilder

INVALID_ID = o3d.t.geometry.RaycastingScene.INVALID_ID


@dataclass(frozen=True, eq=False)
class RayHits:
    """Raw per-ray results; depth is in units of the ray direction's length, inf for no hit.

    Tags are looked up only for the rays a sensor keeps, because at 848x480 the lookups for
    every ray would cost as much as the rest of the frame.
    """

    depth: np.ndarray
    geometry: np.ndarray
    primitive: np.ndarray
    normal: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return self.geometry != INVALID_ID


@dataclass(frozen=True, eq=False)
class HitTags:
    material: np.ndarray
    colour: np.ndarray
    object_index: np.ndarray
    normal: np.ndarray


class RayCaster(Protocol):
    """What a sensor needs from a world."""

    def cast(self, rays: np.ndarray) -> RayHits: ...

    def tags(self, hits: RayHits, rays: np.ndarray) -> HitTags: ...


class TaggedScene:
    """Built once from named mesh builders (one Open3D geometry each), then only queried."""

    def __init__(self, builders: dict[str, MeshBuilder]) -> None:
        self.scene = o3d.t.geometry.RaycastingScene()
        self.geometry_names: list[str] = []
        offsets, colours, materials, objects = [], [], [], []
        count = 0
        for name, builder in builders.items():
            if builder.is_empty():
                continue
            vertices, triangles, colour, material, object_index = builder.arrays()
            geometry_id = self.scene.add_triangles(
                o3d.core.Tensor(vertices), o3d.core.Tensor(triangles)
            )
            if geometry_id != len(self.geometry_names):
                raise RuntimeError("Open3D geometry ids are expected to count up from 0")
            self.geometry_names.append(name)
            offsets.append(count)
            count += len(triangles)
            colours.append(colour)
            materials.append(material)
            objects.append(object_index)
        if not count:
            raise ValueError("a scene needs at least one triangle")
        self.triangle_count = count
        self._offsets = np.array(offsets, dtype=np.int64)
        self._colours = np.concatenate(colours)
        self._materials = np.concatenate(materials)
        self._objects = np.concatenate(objects)
        # Embree builds its BVH lazily on the first query: pay that here, not in frame one.
        self.scene.cast_rays(o3d.core.Tensor(np.array([[0, 0, 10, 0, 0, -1]], np.float32)))

    def cast(self, rays: np.ndarray) -> RayHits:
        """Cast (N, 6) float32 rays [origin, direction] (no copy if already float32)."""
        rays = np.ascontiguousarray(rays, dtype=np.float32)
        result = self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays))
        return RayHits(
            result["t_hit"].numpy(),
            result["geometry_ids"].numpy(),
            result["primitive_ids"].numpy(),
            result["primitive_normals"].numpy(),
        )

    def tags(self, hits: RayHits, rays: np.ndarray) -> HitTags:
        """Material, colour, object index and normal of the selected rays, all of which hit."""
        geometry = np.take(hits.geometry, rays)
        triangle = np.take(self._offsets, geometry) + np.take(hits.primitive, rays)
        return HitTags(
            np.take(self._materials, triangle),
            np.take(self._colours, triangle, axis=0),
            np.take(self._objects, triangle),
            np.take(hits.normal, rays, axis=0),
        )
