"""Synthetic coloured clouds of a vineyard row with fruit crates, for the target detector's
unit and DDS tests."""

from __future__ import annotations

import numpy as np

CAMERA = np.array([0.25, 0.0, 0.45])
# A D455 depth pixel at 424 x 240 spans about 3.6 mrad: points per square metre at range r.
DENSITY_AT_ONE_METRE = 1.0 / 0.0036**2
CRATE_RED = (220, 60, 30)
SOIL = (115, 90, 65)
GRASS = (70, 140, 50)
CANOPY = (60, 120, 40)
TRUNK = (95, 70, 50)
POST = (120, 105, 85)


def shaded(base, count: int, rng: np.random.Generator, spread: float = 0.08) -> np.ndarray:
    """Per-point shade plus sensor noise, like the simulator's per-triangle variation."""
    shade = rng.normal(1.0, spread, (count, 1))
    noise = rng.normal(0.0, 4.0, (count, 3))
    return np.clip(np.asarray(base, float) * shade + noise, 0, 255).astype(np.uint8)


def with_depth_noise(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """D455-like noise along the viewing ray, 0.002 z^2 RMS."""
    rays = points - CAMERA
    ranges = np.linalg.norm(rays, axis=1, keepdims=True)
    return points + rays / ranges * rng.normal(0.0, 0.002 * ranges**2)


def box_surface(centre, size, colour, rng, density_scale: float = 1.0):
    """Points on the faces of an axis-aligned box that face the camera, at camera density."""
    centre, half = np.asarray(centre, float), 0.5 * np.asarray(size, float)
    points = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            normal = np.zeros(3)
            normal[axis] = sign
            face_centre = centre + normal * half
            to_camera = CAMERA - face_centre
            distance = np.linalg.norm(to_camera)
            cosine = float(normal @ to_camera) / distance
            if cosine <= 0.0:
                continue
            others = [a for a in range(3) if a != axis]
            area = 4.0 * half[others[0]] * half[others[1]]
            count = int(density_scale * DENSITY_AT_ONE_METRE * area * cosine / distance**2)
            face = np.repeat(face_centre[None], count, axis=0)
            for other in others:
                face[:, other] += rng.uniform(-half[other], half[other], count)
            points.append(face)
    points = np.concatenate(points) if points else np.zeros((0, 3))
    return with_depth_noise(points, rng), shaded(colour, len(points), rng)


def vineyard_background(rng: np.random.Generator, total: int = 100_000):
    """Ground, grass, two vine rows (canopy, trunks) and posts ahead of the rover."""
    parts = []
    ground_count, grass_count = int(0.5 * total), int(0.1 * total)
    canopy_count, trunk_count, post_count = int(0.3 * total), int(0.06 * total), int(0.04 * total)
    # Ground: denser near the rover, as a camera sees it.
    x = 0.6 + 5.4 * rng.random(ground_count) ** 2
    y = rng.uniform(-1.0, 1.0, ground_count) * (0.3 + 0.95 * x)
    ground = np.column_stack((x, y, rng.normal(0.0, 0.01, ground_count)))
    parts.append((ground, shaded(SOIL, ground_count, rng)))
    x = rng.uniform(0.6, 6.0, grass_count)
    grass = np.column_stack((x, rng.uniform(-1.0, 1.0, grass_count) * (0.3 + 0.95 * x),
                             rng.uniform(0.0, 0.15, grass_count)))
    parts.append((grass, shaded(GRASS, grass_count, rng)))
    for side in (-1.0, 1.0):
        x = rng.uniform(0.8, 6.0, canopy_count // 2)
        canopy = np.column_stack((x, side * rng.normal(1.1, 0.12, len(x)),
                                  rng.uniform(0.5, 1.8, len(x))))
        parts.append((canopy, shaded(CANOPY, len(canopy), rng, 0.15)))
        plants = np.arange(1.0, 6.0, 1.1)
        index = rng.integers(0, len(plants), trunk_count // 2)
        trunks = np.column_stack((plants[index] + rng.normal(0, 0.03, len(index)),
                                  side * (1.05 + rng.normal(0, 0.03, len(index))),
                                  rng.uniform(0.0, 0.7, len(index))))
        parts.append((trunks, shaded(TRUNK, len(trunks), rng, 0.1)))
        index = rng.integers(0, 2, post_count // 2)
        posts = np.column_stack(((1.5, 5.5)[0] + 4.0 * index + rng.normal(0, 0.03, len(index)),
                                 side * (1.0 + rng.normal(0, 0.03, len(index))),
                                 rng.uniform(0.0, 1.9, len(index))))
        parts.append((posts, shaded(POST, len(posts), rng)))
    points = np.concatenate([part[0] for part in parts])
    colours = np.concatenate([part[1] for part in parts])
    return points.astype(np.float32), colours


def scene(rng, boxes=(), total: int = 100_000):
    """A background plus boxes given as (centre, size, colour) triples."""
    points, colours = vineyard_background(rng, total)
    for centre, size, colour in boxes:
        box_points, box_colours = box_surface(centre, size, colour, rng)
        points = np.concatenate((points, box_points.astype(np.float32)))
        colours = np.concatenate((colours, box_colours))
    return points, colours


CRATE_SIZE = (0.5, 0.35, 0.3)


def crate_at(x: float, y: float, size=CRATE_SIZE, colour=CRATE_RED):
    return ((x, y, 0.5 * size[2]), size, colour)
