"""Moving objects in the ray-cast world without rebuilding the static scene.

Rebuilding the vineyard's BVH (tens of thousands of triangles) every frame to move one person
would cost more than the frame. Instead each moving object is a small Open3D scene of its own,
built once in its local frame: a frame's rays are moved into that frame (a rigid transform
keeps their lengths, so hit distances stay comparable), cast, and per ray the nearer of the
static and the moving hit wins. A bounding-cylinder test first keeps the extra cast to the
rays that can reach the object, so a person out of view costs a fraction of a millisecond.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from vineyard_nav.sim.meshes import MeshBuilder
from vineyard_nav.sim.scene import INVALID_ID, HitTags, RayHits, TaggedScene


class MovingMesh:
    """One rigid, upright mesh with its triangle tags, cast in its own frame.

    Upright: poses turn it about the vertical only (a person, a cart), which lets a vertical
    bounding cylinder cull the rays. `pose` (4x4, local -> world) is replaced whole on every
    move, so a cast on another thread sees one consistent pose.
    """

    def __init__(self, builder: MeshBuilder) -> None:
        vertices, triangles, colours, materials, objects = builder.arrays()
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(triangles))
        self.colours, self.materials, self.objects = colours, materials, objects
        low, high = vertices.min(axis=0), vertices.max(axis=0)
        self.axis = 0.5 * (low[:2] + high[:2]).astype(np.float64)
        self.radius = float(np.max(np.hypot(*(vertices[:, :2] - self.axis).T)))
        self.bottom, self.top = float(low[2]), float(high[2])
        self.triangle_count = len(triangles)
        self.pose = np.eye(4)
        self.scene.cast_rays(o3d.core.Tensor(np.array([[0, 0, 10, 0, 0, -1]], np.float32)))

    def set_pose(self, matrix: np.ndarray) -> None:
        self.pose = np.array(matrix, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class PlanView:
    """The plan-view (x, y) parts of a ray set, computed once per cast for every moving mesh.
    A sensor's rays share one origin, which then is kept as a scalar: the cull's arithmetic
    per ray halves."""

    origin_x: np.ndarray | np.float32
    origin_y: np.ndarray | np.float32
    direction_x: np.ndarray
    direction_y: np.ndarray
    planar: np.ndarray

    @classmethod
    def of(cls, rays: np.ndarray) -> PlanView:
        origin_x, origin_y = rays[:, 0], rays[:, 1]
        if len(rays) and (origin_x == origin_x[0]).all() and (origin_y == origin_y[0]).all():
            origin_x, origin_y = origin_x[0], origin_y[0]
        direction_x, direction_y = rays[:, 3], rays[:, 4]
        planar = direction_x * direction_x
        planar += direction_y * direction_y
        return cls(origin_x, origin_y, direction_x, direction_y, planar)


def _pick(values: np.ndarray | np.float32, index: np.ndarray) -> np.ndarray | np.float32:
    return values if np.ndim(values) == 0 else values[index]


def rays_near_cylinder(rays: np.ndarray, axis: np.ndarray, radius: float,
                       z_range: tuple[float, float], limit: np.ndarray,
                       plan: PlanView | None = None) -> np.ndarray:
    """Indices of the rays that enter the vertical cylinder (axis x y, radius, z range) ahead
    of their origin and before their static hit (limit, in units of the ray's length)."""
    plan = PlanView.of(rays) if plan is None else plan
    offset_x = np.float32(axis[0]) - plan.origin_x
    offset_y = np.float32(axis[1]) - plan.origin_y
    cross = offset_x * plan.direction_y
    cross -= offset_y * plan.direction_x
    radius_squared = np.float32(radius * radius)
    near = np.flatnonzero(cross * cross <= radius_squared * plan.planar)
    if not len(near):
        return near
    # Where along each remaining ray its plan view is inside the circle: [enter, leave].
    # A vertical ray stays at one plan point: inside for all of it, or not at all.
    planar = plan.planar[near].astype(np.float64)
    offset_x, offset_y = _pick(offset_x, near), _pick(offset_y, near)
    direction_x, direction_y = plan.direction_x[near], plan.direction_y[near]
    vertical = planar < 1e-12
    inside = offset_x**2 + offset_y**2 <= radius_squared
    safe = np.where(vertical, 1.0, planar)
    middle = (offset_x * direction_x + offset_y * direction_y) / safe
    half = np.sqrt(np.maximum(radius_squared * planar - cross[near] ** 2, 0.0)) / safe
    enter = np.where(vertical, 0.0, middle - half)
    leave = np.where(vertical, np.where(inside, np.inf, -np.inf), middle + half)
    height, rise = rays[near, 2], rays[near, 5]
    z_enter = height + enter * rise
    z_leave = np.where(vertical, np.where(rise > 0, np.inf, -np.inf), height + leave * rise)
    low, high = np.minimum(z_enter, z_leave), np.maximum(z_enter, z_leave)
    keep = (leave > 0.0) & (enter < limit[near]) & (high >= z_range[0]) & (low <= z_range[1])
    return near[keep]


class DynamicScene:
    """A static TaggedScene plus moving meshes, queried exactly like a TaggedScene."""

    def __init__(self, static: TaggedScene, moving: list[MovingMesh] | None = None) -> None:
        self.static = static
        self.moving = list(moving or [])
        self._first_id = len(static.geometry_names)

    def cast(self, rays: np.ndarray) -> RayHits:
        rays = np.ascontiguousarray(rays, dtype=np.float32)
        hits = self.static.cast(rays)
        if not self.moving:
            return hits
        # The arrays are this cast's own (fresh Open3D outputs), so they are updated in place.
        depth, geometry, primitive, normal = hits.depth, hits.geometry, hits.primitive, hits.normal
        plan = PlanView.of(rays)
        for number, mesh in enumerate(self.moving):
            pose = mesh.pose
            rotation, translation = pose[:3, :3], pose[:3, 3]
            axis = rotation[:2, :2] @ mesh.axis + translation[:2]
            z_range = (mesh.bottom + translation[2], mesh.top + translation[2])
            candidates = rays_near_cylinder(rays, axis, mesh.radius, z_range, depth, plan)
            if not len(candidates):
                continue
            local = np.empty((len(candidates), 6), dtype=np.float32)
            # Row vectors: (R^T v)^T = v^T R.
            rotation32 = rotation.astype(np.float32)
            local[:, :3] = (rays[candidates, :3] - translation.astype(np.float32)) @ rotation32
            local[:, 3:] = rays[candidates, 3:] @ rotation32
            result = mesh.scene.cast_rays(o3d.core.Tensor.from_numpy(local))
            moving_depth = result["t_hit"].numpy()
            nearer = moving_depth < depth[candidates]
            if not nearer.any():
                continue
            won = candidates[nearer]
            depth[won] = moving_depth[nearer]
            geometry[won] = self._first_id + number
            primitive[won] = result["primitive_ids"].numpy()[nearer]
            normal[won] = result["primitive_normals"].numpy()[nearer] @ rotation.T
        return hits

    def tags(self, hits: RayHits, rays: np.ndarray) -> HitTags:
        """As TaggedScene.tags; hits on moving meshes take their tags from the mesh."""
        geometry = np.take(hits.geometry, rays)
        on_moving = (geometry >= self._first_id) & (geometry != INVALID_ID)
        if not self.moving or not on_moving.any():
            return self.static.tags(hits, rays)
        count = len(rays)
        material = np.empty(count, dtype=np.uint8)
        colour = np.empty((count, 3), dtype=np.uint8)
        objects = np.empty(count, dtype=np.int32)
        static = ~on_moving
        static_tags = self.static.tags(hits, np.asarray(rays)[static])
        material[static], colour[static] = static_tags.material, static_tags.colour
        objects[static] = static_tags.object_index
        for number, mesh in enumerate(self.moving):
            mine = geometry == self._first_id + number
            if not mine.any():
                continue
            triangle = np.take(hits.primitive, np.asarray(rays)[mine])
            material[mine] = mesh.materials[triangle]
            colour[mine] = mesh.colours[triangle]
            objects[mine] = mesh.objects[triangle]
        return HitTags(material, colour, objects, np.take(hits.normal, rays, axis=0))
