"""Synthetic D455-like vineyard clouds with known inner row borders, for the row-fitting tests.

Every pixel ray of a 87x58 degree depth camera is cast against a simple vineyard, so density
falls off with range, plants hide what is behind them and the next row shows only through the
gap a missing plant leaves, as in a real frame. The row frame has s along the row and l across
it (l = 0 on the row's centre line, +l left); the rover stands on the ground at s = 0,
l = rover_offset with its x axis turned row_angle_deg from the row, possibly rolled and
pitched. Canopy faces get leaf roughness outward only, so the inner border is exactly at
|l| = half_width.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vineyard_nav.core.geometry import Line
from vineyard_nav.core.transforms import CameraMount, rotation_from_rpy

D455_HALF_FOV = (math.radians(43.5), math.radians(29.0))


@dataclass(frozen=True)
class Box:
    """An obstacle standing on the ground, centred at (x, y) of the level rover frame."""

    x: float
    y: float
    size: tuple[float, float, float] = (0.4, 0.4, 0.6)


@dataclass(frozen=True)
class Vineyard:
    half_width: float = 0.91
    row_angle_deg: float = 0.0
    rover_offset: float = 0.0
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    plant_spacing: float = 1.1
    canopy_bottom: float = 0.5
    canopy_top: float = 1.8
    canopy_thickness: float = 0.4
    canopy_density: float = 1.0
    leaf_roughness: float = 0.05
    trunk_width: float = 0.08
    rows_start: float = -1.0
    rows_end: float = 30.0
    missing_left: tuple[int, ...] = ()
    missing_right: tuple[int, ...] = ()
    left_row: bool = True
    right_row: bool = True
    next_rows: bool = True
    post_spacing: float | None = None
    grass_height: float = 0.0
    ground: bool = True
    pergola: bool = False
    obstacles: tuple[Box, ...] = field(default=())
    depth_noise: bool = False
    max_range: float = 12.0
    width: int = 424
    height: int = 240

    @property
    def row_spacing(self) -> float:
        """Plant line to plant line."""
        return 2.0 * self.half_width + self.canopy_thickness


def true_borders(scene: Vineyard) -> tuple[Line, Line]:
    """The inner borders y = a x + b in the level rover frame."""
    angle = math.radians(scene.row_angle_deg)
    slope, cosine = math.tan(angle), math.cos(angle)
    return (Line(slope, (scene.half_width - scene.rover_offset) / cosine),
            Line(slope, (-scene.half_width - scene.rover_offset) / cosine))


def vineyard_cloud(scene: Vineyard, seed: int = 0, frame: str = "base",
                   mount: CameraMount | None = None) -> np.ndarray:
    """(width * height, 3) float32 cloud; NaN rows where a pixel has no depth (sky, range).

    frame "camera" gives the optical frame (z forward, x right, y down), "base" base_link.
    """
    rng = np.random.default_rng(seed)
    mount = mount or CameraMount()
    camera_to_base = mount.matrix(optical=True)
    tilt = rotation_from_rpy(math.radians(scene.roll_deg), math.radians(scene.pitch_deg), 0.0)
    optical_rays = _pixel_rays(scene.width, scene.height)
    origin = tilt @ camera_to_base[:3, 3]
    rays = optical_rays @ (tilt @ camera_to_base[:3, :3]).T
    depth = _cast(scene, origin, rays, rng)
    if scene.depth_noise:
        depth = depth + rng.normal(0.0, 1.0, len(depth)) * 0.002 * depth**2
    optical = optical_rays * depth[:, None]
    if frame == "camera":
        return optical.astype(np.float32)
    base = optical @ camera_to_base[:3, :3].T + camera_to_base[:3, 3]
    return base.astype(np.float32)


def _pixel_rays(width: int, height: int) -> np.ndarray:
    """Optical-frame ray of every pixel, scaled to unit optical depth."""
    u = (np.arange(width) + 0.5) / width * 2.0 - 1.0
    v = (np.arange(height) + 0.5) / height * 2.0 - 1.0
    u, v = np.meshgrid(u * math.tan(D455_HALF_FOV[0]), v * math.tan(D455_HALF_FOV[1]))
    return np.column_stack([u.ravel(), v.ravel(), np.ones(u.size)])


@dataclass(frozen=True)
class _Rays:
    """Rays in the row frame: s and l of origin and direction, plus world z and xy."""

    origin: np.ndarray
    direction: np.ndarray
    s0: float
    ds: np.ndarray
    l0: float
    dl: np.ndarray

    def at(self, t: np.ndarray, axis: int) -> np.ndarray:
        return self.origin[axis] + t * self.direction[:, axis]


def _cast(scene: Vineyard, origin: np.ndarray, direction: np.ndarray,
          rng: np.random.Generator) -> np.ndarray:
    angle = math.radians(scene.row_angle_deg)
    cos, sin = math.cos(angle), math.sin(angle)
    rays = _Rays(origin, direction,
                 s0=cos * origin[0] + sin * origin[1],
                 ds=cos * direction[:, 0] + sin * direction[:, 1],
                 l0=-sin * origin[0] + cos * origin[1] + scene.rover_offset,
                 dl=-sin * direction[:, 0] + cos * direction[:, 1])
    hits = [_ground_hit(scene, rays, rng)]
    for side, present, missing in ((1.0, scene.left_row, scene.missing_left),
                                   (-1.0, scene.right_row, scene.missing_right)):
        if present:
            hits.extend(_row_hits(scene, rays, side, missing, rng))
        if scene.next_rows:
            hits.extend(_next_row_hits(scene, rays, side, rng))
    if scene.pergola:
        hits.append(_roof_hit(scene, rays, rng))
    hits.extend(_box_hit(box, rays) for box in scene.obstacles)
    depth = np.min(np.stack(hits), axis=0)
    depth[~(depth < scene.max_range)] = np.nan
    return depth


def _ground_hit(scene: Vineyard, rays: _Rays, rng) -> np.ndarray:
    if not scene.ground:
        return np.full(len(rays.dl), np.inf)
    height = rng.uniform(0.0, scene.grass_height, len(rays.dl)) if scene.grass_height else 0.0
    dz = rays.direction[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (height - rays.origin[2]) / dz
    return np.where((dz < 0.0) & (t > 0.0), t, np.inf)


def _face_hit(rays: _Rays, lateral: np.ndarray | float, z_range: tuple[float, float],
              keep_s) -> np.ndarray:
    """Ray parameter of a vertical face l = lateral within a height band, or inf."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (lateral - rays.l0) / rays.dl
        z = rays.at(t, 2)
        s = rays.s0 + t * rays.ds
        hit = (t > 0.0) & (z >= z_range[0]) & (z <= z_range[1]) & keep_s(s)
    return np.where(hit, t, np.inf)


def _row_hits(scene: Vineyard, rays: _Rays, side: float, missing: tuple[int, ...], rng):
    count = len(rays.dl)

    def planted(s: np.ndarray) -> np.ndarray:
        plant = np.floor(s / scene.plant_spacing + 0.5)
        inside = (s >= scene.rows_start) & (s <= scene.rows_end)
        return inside & ~np.isin(plant, missing)

    def dense(s: np.ndarray) -> np.ndarray:
        return planted(s) & (rng.random(count) < scene.canopy_density)

    def near_plant(centres_spacing: float, half: float):
        def keep(s: np.ndarray) -> np.ndarray:
            offset = np.abs(s - centres_spacing * np.round(s / centres_spacing))
            return planted(s) & (offset <= half)
        return keep

    face = scene.half_width
    canopy = (scene.canopy_bottom, scene.canopy_top)
    rough = rng.uniform(0.0, scene.leaf_roughness, count)
    yield _face_hit(rays, side * (face + rough), canopy, dense)
    back = face + scene.canopy_thickness - rough
    yield _face_hit(rays, side * back, canopy, dense)
    if scene.pergola:  # trunks climb to the roof on the row's inner line
        trunk_face, trunk_top = face, 2.3
    else:  # trunks stand on the plant line, under the canopy
        trunk_face = face + 0.5 * (scene.canopy_thickness - scene.trunk_width)
        trunk_top = scene.canopy_bottom
    yield _face_hit(rays, side * trunk_face, (0.0, trunk_top),
                    near_plant(scene.plant_spacing, 0.5 * scene.trunk_width))
    if scene.post_spacing:
        yield _face_hit(rays, side * face, (0.0, 2.0), near_plant(scene.post_spacing, 0.04))


def _next_row_hits(scene: Vineyard, rays: _Rays, side: float, rng):
    face = scene.half_width + scene.row_spacing
    count = len(rays.dl)
    rough = rng.uniform(0.0, scene.leaf_roughness, count)
    band = (scene.canopy_bottom, scene.canopy_top)

    def keep(s: np.ndarray) -> np.ndarray:
        return (s >= scene.rows_start) & (s <= scene.rows_end)

    yield _face_hit(rays, side * (face + rough), band, keep)


def _roof_hit(scene: Vineyard, rays: _Rays, rng) -> np.ndarray:
    """A pergola's leafy roof over the whole row, 2.1-2.4 m up (above z_max)."""
    height = 2.1 + rng.uniform(0.0, 0.3, len(rays.dl))
    dz = rays.direction[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (height - rays.origin[2]) / dz
        lateral = rays.l0 + t * rays.dl
    hit = (dz > 0.0) & (t > 0.0) & (np.abs(lateral) < scene.half_width + scene.row_spacing)
    return np.where(hit, t, np.inf)


def _box_hit(box: Box, rays: _Rays) -> np.ndarray:
    """Slab intersection with an axis-aligned box of the level rover frame."""
    low = np.array([box.x - 0.5 * box.size[0], box.y - 0.5 * box.size[1], 0.0])
    high = np.array([box.x + 0.5 * box.size[0], box.y + 0.5 * box.size[1], box.size[2]])
    with np.errstate(divide="ignore", invalid="ignore"):
        first = (low - rays.origin) / rays.direction
        second = (high - rays.origin) / rays.direction
    entry = np.nanmax(np.minimum(first, second), axis=1)
    leave = np.nanmin(np.maximum(first, second), axis=1)
    return np.where((entry <= leave) & (entry > 0.0), entry, np.inf)


def sky_only(count: int = 1000) -> np.ndarray:
    """A frame with no depth at all (all NaN), as in open sky or direct sun."""
    return np.full((count, 3), np.nan, dtype=np.float32)
