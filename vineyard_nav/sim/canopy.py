"""Vine canopies: blobs of foliage per plant in one of the trellis forms, varied per plant.

A canopy is a set of lumpy ellipsoids over the plant's stretch of row. The trellis form decides
where the blobs sit (a narrow trained wall, a wide trimmed hedge, or a sprawl that widens
upward); the per-plant shape (vigour, width, band, density) and lumpiness make neighbouring
vines differ, as they do in a real row, so that a row follower cannot rely on a perfect wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vineyard_nav.sim.meshes import Material, MeshBuilder, ellipsoid_template, instance, rotation_z
from vineyard_nav.sim.scenario import PlantSettings
from vineyard_nav.sim.terrain import Terrain
from vineyard_nav.sim.variety import VarietySettings

ELLIPSOID = ellipsoid_template()
CANOPY_COLOURS = np.array([(55, 110, 35), (75, 130, 40), (45, 95, 30), (90, 140, 55)])
CANOPY_CELL_LENGTH = 0.4
CANOPY_CELL_HEIGHT = 0.33
HEDGE_CELL_DEPTH = 0.25
# A sprawl canopy is this share of its full width at the bottom of its band.
SPRAWL_BASE_WIDTH = 0.3
# The solid part of a blob for collisions: its outer shell is a few leaves a rover brushes.
CANOPY_COLLISION_FRACTION = 0.6
# Sprawling foliage above this height (m) hangs over the rover instead of stopping it.
SOLID_CANOPY_HEIGHT = 1.0
# Per-plant factors are drawn normal and clipped at this many standard deviations (and to
# [0.5, 1.5]), so the widest canopy a scenario can produce is known in advance.
CLIP_SIGMAS = 2.0

Footprint = tuple[float, float, float, float, float]


@dataclass(frozen=True)
class CanopyShape:
    """One plant's canopy: band above the ground (m), full width across the row, leaf density."""

    bottom: float
    top: float
    width: float
    density: float


@dataclass(frozen=True)
class Blobs:
    """Blob centres (row frame: along, across, height) and half extents; solid marks the
    blobs that count for collisions (the trained wall, not loose shoots)."""

    along: np.ndarray
    across: np.ndarray
    height: np.ndarray
    half_along: np.ndarray
    half_across: np.ndarray
    half_height: np.ndarray
    solid: np.ndarray


def _clipped_factor(spread: float) -> tuple[float, float]:
    return max(0.5, 1.0 - CLIP_SIGMAS * spread), min(1.5, 1.0 + CLIP_SIGMAS * spread)


def widest_canopy_factor(variety: VarietySettings) -> float:
    """Largest per-plant canopy width over plants.canopy_width the variety can draw."""
    vigour = _clipped_factor(variety.vigour_spread)[1]
    return _clipped_factor(variety.width_spread)[1] * (0.6 + 0.4 * vigour)


def plant_canopies(settings: PlantSettings, count: int, rng: np.random.Generator
                   ) -> list[CanopyShape]:
    """Per-plant canopy shapes along one row; a uniform variety draws nothing.

    Vigour scales the band (weak vines stop short, the bottom stays at the fruiting wire),
    the width and the leaf density; width and band edges also vary on their own.
    """
    base = CanopyShape(settings.canopy_bottom, settings.canopy_top, settings.canopy_width,
                       settings.canopy_density)
    variety = settings.variety
    if variety.uniform_canopy:
        return [base] * count
    vigour = np.clip(rng.normal(1.0, variety.vigour_spread, count),
                     *_clipped_factor(variety.vigour_spread))
    weak = rng.random(count) < variety.weak_fraction
    vigour[weak] = rng.uniform(0.25, 0.55, int(weak.sum()))
    width_factor = np.clip(rng.normal(1.0, variety.width_spread, count),
                           *_clipped_factor(variety.width_spread))
    limit = CLIP_SIGMAS * variety.height_spread
    bottom = base.bottom + np.clip(rng.normal(0.0, variety.height_spread, count), -limit, limit)
    top = base.top + np.clip(rng.normal(0.0, variety.height_spread, count), -limit, limit)
    bottom = np.maximum(bottom, 0.05)
    top = np.minimum(bottom + np.maximum(top - bottom, 0.2) * (0.4 + 0.6 * vigour), 4.0)
    width = np.clip(base.width * width_factor * (0.6 + 0.4 * vigour), 0.05, 2.0)
    density = np.clip(base.density * (0.5 + 0.5 * vigour), 0.1, 1.0)
    return [CanopyShape(float(b), float(t), float(w), float(d))
            for b, t, w, d in zip(bottom, top, width, density, strict=True)]


def add_canopy(
    builder: MeshBuilder,
    x: float,
    y: float,
    heading: float,
    shape: CanopyShape,
    settings: PlantSettings,
    terrain: Terrain,
    object_number: int,
    rng: np.random.Generator,
    variety_rng: np.random.Generator,
) -> Footprint:
    """Add one plant's canopy mesh; return its solid plan-view footprint box
    (x, y, half length, half width, yaw).

    rng draws what every canopy draws; variety_rng draws only for lumpiness, so a lumpy row
    keeps the blob layout of the smooth one.
    """
    form = settings.trellis
    if form == "hedge":
        blobs = _hedge_blobs(shape, settings.spacing, rng)
    elif form == "sprawl":
        blobs = _sprawl_blobs(shape, settings.spacing, rng)
    else:
        blobs = _wall_blobs(shape, settings.spacing, rng)
    count = len(blobs.along)
    lumpiness = settings.variety.lumpiness
    if lumpiness > 0.0:
        size = np.exp(np.clip(variety_rng.normal(0.0, 0.35 * lumpiness, count), -0.7, 0.7))
        blobs = Blobs(blobs.along, blobs.across, blobs.height, blobs.half_along * size,
                      blobs.half_across * np.sqrt(size), blobs.half_height * size, blobs.solid)
    cos_h, sin_h = math.cos(heading), math.sin(heading)
    centre_x = x + blobs.along * cos_h - blobs.across * sin_h
    centre_y = y + blobs.along * sin_h + blobs.across * cos_h
    ground = float(terrain.height(x, y))
    translations = np.stack([centre_x, centre_y, ground + blobs.height], axis=1)
    scales = np.stack([blobs.half_along, blobs.half_across, blobs.half_height], axis=1)
    yaws = heading + rng.uniform(-0.3, 0.3, count)
    jitter = rng.uniform(0.75, 1.25, (count, len(ELLIPSOID[0])))
    if lumpiness > 0.0:
        jitter *= variety_rng.uniform(1.0 - 0.3 * lumpiness, 1.0 + 0.3 * lumpiness, jitter.shape)
    vertices, triangles = instance(ELLIPSOID, scales, rotation_z(yaws), translations, jitter)
    base_colours = CANOPY_COLOURS[rng.integers(0, len(CANOPY_COLOURS), count)]
    per_triangle = np.repeat(base_colours, len(ELLIPSOID[1]), axis=0)
    colours = np.clip(
        per_triangle * rng.normal(1.0, 0.12, (len(triangles), 1)), 0, 255
    ).astype(np.uint8)
    builder.add(vertices, triangles, Material.CANOPY, colours, object_number)
    return _footprint(x, y, heading, blobs)


def _footprint(x: float, y: float, heading: float, blobs: Blobs) -> Footprint:
    solid = CANOPY_COLLISION_FRACTION
    wall = blobs.solid
    along, across = blobs.along[wall], blobs.across[wall]
    half_along, half_across = blobs.half_along[wall], blobs.half_across[wall]
    along_min = float(np.min(along - solid * half_along))
    along_max = float(np.max(along + solid * half_along))
    across_min = float(np.min(across - solid * half_across))
    across_max = float(np.max(across + solid * half_across))
    middle_along, middle_across = 0.5 * (along_min + along_max), 0.5 * (across_min + across_max)
    cos_h, sin_h = math.cos(heading), math.sin(heading)
    return (
        x + middle_along * cos_h - middle_across * sin_h,
        y + middle_along * sin_h + middle_across * cos_h,
        0.5 * (along_max - along_min),
        0.5 * (across_max - across_min),
        heading,
    )


def _grid(spacing: float, shape: CanopyShape) -> tuple[int, int, float, float]:
    band = shape.top - shape.bottom
    columns = max(2, round(spacing / CANOPY_CELL_LENGTH))
    layers = max(2, round(band / CANOPY_CELL_HEIGHT))
    return columns, layers, spacing / columns, band / layers


def _wall_blobs(shape: CanopyShape, spacing: float, rng: np.random.Generator) -> Blobs:
    """Vertical shoot positioning: a hedge-like foliage wall one blob thick.

    Blobs sit on a jittered grid (cells along the row x layers up the canopy band) so the wall
    is continuous like a trained canopy; each cell is filled with probability rising with
    density, and a few shoots stick out into the lane, so the inner edge is ragged and low
    density leaves see-through holes.
    """
    density, width = shape.density, shape.width
    columns, layers, cell_length, cell_height = _grid(spacing, shape)
    column, layer = (g.ravel() for g in np.meshgrid(np.arange(columns), np.arange(layers)))
    filled = rng.random(len(column)) < 0.3 + 0.7 * density
    filled[rng.integers(0, len(column))] = True
    column, layer = column[filled], layer[filled]
    shoots = rng.poisson(1.5 * density + 0.5)
    count = len(column) + shoots
    along = np.concatenate([
        (column + 0.5) * cell_length - 0.5 * spacing
        + rng.uniform(-0.3, 0.3, len(column)) * cell_length,
        rng.uniform(-0.5, 0.5, shoots) * spacing,
    ])
    height = np.concatenate([
        shape.bottom + (layer + 0.5) * cell_height + rng.uniform(-0.3, 0.3, len(column))
        * cell_height,
        rng.uniform(shape.bottom + 0.3 * cell_height, shape.top - 0.3 * cell_height, shoots),
    ])
    size = 0.75 + 0.25 * density
    half_along = rng.uniform(0.55, 0.85, count) * cell_length * size
    half_height = rng.uniform(0.5, 0.8, count) * cell_height * size
    half_across = rng.uniform(0.35, 0.5, count) * width
    across = rng.normal(0.0, 0.08 * width, count)
    shoot_side = rng.choice([-1.0, 1.0], shoots)
    across[len(column):] = shoot_side * rng.uniform(0.2, 0.35, shoots) * width
    # Shoots are a few soft leaves a rover brushes aside: only the wall counts as solid.
    solid = np.arange(count) < len(column)
    return Blobs(along, across, height, half_along, half_across, half_height, solid)


def _hedge_blobs(shape: CanopyShape, spacing: float, rng: np.random.Generator) -> Blobs:
    """A trimmed hedge: the wall is filled across its whole width with several blob slabs,
    so its faces are flat and it is opaque except at low density; trimming leaves few shoots."""
    density, width = shape.density, shape.width
    columns, layers, cell_length, cell_height = _grid(spacing, shape)
    slabs = max(2, round(width / HEDGE_CELL_DEPTH))
    cell_depth = width / slabs
    column, layer, slab = (g.ravel() for g in np.meshgrid(
        np.arange(columns), np.arange(layers), np.arange(slabs), indexing="ij"))
    filled = rng.random(len(column)) < 0.45 + 0.55 * density
    filled[rng.integers(0, len(column))] = True
    column, layer, slab = column[filled], layer[filled], slab[filled]
    wall = len(column)
    shoots = rng.poisson(0.5 * density + 0.2)
    count = wall + shoots
    along = np.concatenate([
        (column + 0.5) * cell_length - 0.5 * spacing + rng.uniform(-0.3, 0.3, wall)
        * cell_length,
        rng.uniform(-0.5, 0.5, shoots) * spacing,
    ])
    height = np.concatenate([
        shape.bottom + (layer + 0.5) * cell_height + rng.uniform(-0.3, 0.3, wall) * cell_height,
        rng.uniform(shape.bottom, shape.top, shoots),
    ])
    across = np.concatenate([
        (slab + 0.5) * cell_depth - 0.5 * width + rng.uniform(-0.2, 0.2, wall) * cell_depth,
        rng.choice([-1.0, 1.0], shoots) * rng.uniform(0.5, 0.65, shoots) * width,
    ])
    size = 0.8 + 0.2 * density
    half_along = rng.uniform(0.6, 0.9, count) * cell_length * size
    half_height = rng.uniform(0.55, 0.85, count) * cell_height * size
    half_across = rng.uniform(0.6, 0.9, count) * cell_depth * size
    return Blobs(along, across, height, half_along, half_across, half_height,
                 np.arange(count) < wall)


def _sprawl_blobs(shape: CanopyShape, spacing: float, rng: np.random.Generator) -> Blobs:
    """Sprawling shoots from a high wire: the canopy widens from SPRAWL_BASE_WIDTH of its
    width at the bottom to the full width at the top, where shoots hang down on both sides.

    Only foliage reaching below SOLID_CANOPY_HEIGHT is solid (the lowest layer if none does):
    the wide top hangs over a rover.
    """
    density = shape.density
    columns, layers, cell_length, cell_height = _grid(spacing, shape)
    column, layer, side = (g.ravel() for g in np.meshgrid(
        np.arange(columns), np.arange(layers), np.array([-1.0, 1.0]), indexing="ij"))
    rise = (layer + 0.5) / layers
    spread = 0.5 * shape.width * (SPRAWL_BASE_WIDTH + (1.0 - SPRAWL_BASE_WIDTH) * rise)
    filled = rng.random(len(column)) < (0.3 + 0.7 * density) * (0.6 + 0.4 * rise)
    filled[rng.integers(0, len(column))] = True
    column, layer, side, spread = column[filled], layer[filled], side[filled], spread[filled]
    wall = len(column)
    shoots = rng.poisson(2.0 * density + 0.5)
    count = wall + shoots
    band = shape.top - shape.bottom
    along = np.concatenate([
        (column + 0.5) * cell_length - 0.5 * spacing + rng.uniform(-0.3, 0.3, wall)
        * cell_length,
        rng.uniform(-0.5, 0.5, shoots) * spacing,
    ])
    height = np.concatenate([
        shape.bottom + (layer + 0.5) * cell_height + rng.uniform(-0.3, 0.3, wall) * cell_height,
        shape.top - rng.uniform(0.15, 0.6, shoots) * band,
    ])
    across = np.concatenate([
        side * spread * rng.uniform(0.2, 0.7, wall),
        rng.choice([-1.0, 1.0], shoots) * rng.uniform(0.4, 0.5, shoots) * shape.width,
    ])
    size = 0.75 + 0.25 * density
    half_along = rng.uniform(0.55, 0.85, count) * cell_length * size
    half_height = rng.uniform(0.5, 0.8, count) * cell_height * size
    half_across = np.concatenate([
        rng.uniform(0.4, 0.6, wall) * spread,
        rng.uniform(0.08, 0.15, shoots) * shape.width,
    ])
    # Hanging shoots are long and thin.
    half_height[wall:] *= 1.6
    reaches_down = height - half_height < SOLID_CANOPY_HEIGHT
    solid = (np.arange(count) < wall) & reaches_down
    if not solid.any():
        solid = (np.arange(count) < wall) & (height <= np.min(height[:wall]) + 1e-9)
    return Blobs(along, across, height, half_along, half_across, half_height, solid)
