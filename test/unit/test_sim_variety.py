"""Vegetation variety in the simulated world, checked with the real ray caster: uneven vines,
leaning trunks, winter vines on their trellis and trellis forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vineyard_nav.sim.canopy import plant_canopies, widest_canopy_factor
from vineyard_nav.sim.meshes import Material
from vineyard_nav.sim.plants import BUMPER_HEIGHT
from vineyard_nav.sim.scenario import PlantSettings, Scenario
from vineyard_nav.sim.variety import VarietySettings
from vineyard_nav.sim.world import VineyardWorld

VARIED = {"vigour_spread": 0.3, "weak_fraction": 0.2, "width_spread": 0.3,
          "height_spread": 0.15, "lumpiness": 0.8}
WINTER = {
    "row": {"spacing": 2.0, "length": 15.0},
    "plants": {"spacing": 1.0, "jitter": 0.0, "trunk_height": 0.95,
               "leafless": {"enabled": True, "cordon_height": 0.95, "canes_per_plant": 5}},
    "posts": {"line_post_every": 5, "wire_heights": [0.95, 1.3, 1.65]},
}


def world_from(data: dict) -> VineyardWorld:
    return VineyardWorld.build(Scenario.from_dict(data))


def cast_materials(world: VineyardWorld, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(material per ray, NONE where nothing was hit; hit distance per ray)."""
    hits = world.cast(rays.astype(np.float32))
    material = np.zeros(len(rays), dtype=np.uint8)
    hit = np.flatnonzero(hits.hit)
    material[hit] = world.tags(hits, hit).material
    return material, hits.depth


def down_rays(points: np.ndarray, top: float = 4.0) -> np.ndarray:
    return np.c_[points, np.full(len(points), top), np.zeros((len(points), 2)),
                 -np.ones(len(points))]


def canopy_tops(world: VineyardWorld, row: int = 1) -> np.ndarray:
    """Highest canopy hit of a 5 x 5 grid of down rays over each plant of a row."""
    offsets = np.stack(np.meshgrid(np.linspace(-0.3, 0.3, 5), np.linspace(-0.2, 0.2, 5)),
                       -1).reshape(-1, 2)
    tops = []
    for plant in (p for p in world.plants if p.row == row):
        material, depth = cast_materials(world, down_rays(offsets + np.array([plant.x, plant.y])))
        canopy = material == Material.CANOPY
        tops.append(4.0 - depth[canopy].min() if canopy.any() else 0.0)
    return np.array(tops)


# --- defaults and streams ----------------------------------------------------------------------


def test_spelling_out_every_new_default_builds_the_same_world():
    spelled = Scenario.from_dict({
        "plants": {"trellis": "vsp", "variety": {"vigour_spread": 0.0, "lumpiness": 0.0,
                                                 "trunk_lean_deg": 0.0},
                   "leafless": {"enabled": False}},
        "posts": {"wire_heights": []},
    })
    assert spelled == Scenario()
    default, again = VineyardWorld.build(Scenario()), VineyardWorld.build(spelled)
    assert default.scene.triangle_count == again.scene.triangle_count
    rays = down_rays(np.stack([np.linspace(0, 20, 200), np.linspace(-1, 1, 200)], 1))
    np.testing.assert_array_equal(default.cast(rays.astype(np.float32)).depth,
                                  again.cast(rays.astype(np.float32)).depth)


def test_how_much_vines_vary_never_moves_one():
    def positions(plants: dict) -> list[tuple[float, float]]:
        return [(p.x, p.y) for p in world_from({"seed": 5, "plants": plants}).plants]

    assert positions({}) == positions({"variety": {"trunk_lean_deg": 10.0, "lumpiness": 0.5}})
    varied = positions({"variety": VARIED})
    assert varied == positions({"variety": {**VARIED, "vigour_spread": 0.1}})
    assert varied == positions({"variety": VARIED, "trellis": "hedge"})


# --- per-plant canopy variety --------------------------------------------------------------


def test_uneven_vigour_makes_weak_and_strong_vines():
    uniform_tops = canopy_tops(world_from({"seed": 2}))
    varied_tops = canopy_tops(world_from({"seed": 2, "plants": {"variety": VARIED}}))
    assert np.std(varied_tops) > 2.0 * np.std(uniform_tops)
    assert np.min(varied_tops) < np.min(uniform_tops) - 0.25  # some weak, short vines
    canopies = plant_canopies(PlantSettings(variety=VarietySettings(**VARIED)), 400,
                              np.random.default_rng(0))
    widths = np.array([c.width for c in canopies])
    assert widths.max() <= 0.45 * widest_canopy_factor(VarietySettings(**VARIED)) + 1e-9
    assert np.all([c.top > c.bottom + 0.1 for c in canopies])


def test_leaning_trunks_collide_where_their_mesh_is():
    world = world_from({"plants": {"jitter": 0.0, "variety": {"trunk_lean_deg": 15.0}}})
    centres = world.collision.circle_centres[:len(world.plants)]
    plants = np.array([(p.x, p.y) for p in world.plants])
    offsets = np.linalg.norm(centres - plants, axis=1)
    reach = (0.9 + 0.05 - BUMPER_HEIGHT) * math.tan(math.radians(15.0))
    assert np.median(offsets) > 0.05 and offsets.max() <= reach + 1e-6
    # A ray along the row at bumper height through each collision centre meets the trunk.
    z = world.ground_height(centres[:, 0], centres[:, 1]) + BUMPER_HEIGHT
    rays = np.c_[centres[:, 0] - 0.3, centres[:, 1], z, np.ones(len(z)), np.zeros((len(z), 2))]
    material, depth = cast_materials(world, rays)
    assert np.mean(material == Material.TRUNK) > 0.9
    assert np.median(depth[material == Material.TRUNK]) == pytest.approx(0.3 - 0.04, abs=0.03)


# --- winter vines ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def winter() -> VineyardWorld:
    return world_from(WINTER)


def test_winter_vines_have_wood_and_wires_but_no_leaves(winter):
    row = winter.row_lines[1]
    along = np.linspace(0.5, 14.5, 400)
    # Exactly over the row line the top wire is hit first; 1.5 cm beside it, the cordon.
    material, depth = cast_materials(winter, down_rays(row.point_at(along)))
    assert np.mean(material == Material.WIRE) > 0.9
    assert np.median(4.0 - depth[material == Material.WIRE]) == pytest.approx(1.65, abs=0.01)
    beside = row.point_at(along) + np.array([0.0, 0.015])
    material, depth = cast_materials(winter, down_rays(beside))
    found = set(np.unique(material))
    assert Material.CANOPY not in found and Material.CORDON in found
    cordon_tops = 4.0 - depth[material == Material.CORDON]
    # Canes rise above the cordon; the cordon's top is at its height plus its radius.
    assert np.any(np.abs(cordon_tops - (0.95 + 0.03)) < 0.02)
    assert np.any(cordon_tops > 1.2)


def test_winter_trunks_posts_and_cordon_stop_a_rover(winter):
    kinds = {shape.kind for shape in (*winter.collision.circle_shapes,
                                      *winter.collision.box_shapes)}
    assert kinds == {"trunk", "post", "cordon"}
    line_posts = [s for s in winter.collision.circle_shapes if "_line_" in s.object_id]
    assert len(line_posts) == 4 * 3  # 16 vines per row: a line post after every fifth
    # Straddling the row line midway between two vines: only the cordon is in the way.
    first, second = [p for p in winter.plants if p.row == 1][:2]
    x, y = winter.row_lines[1].point_at(0.5 * (first.along + second.along))
    hits = winter.collision.hits(float(x), float(y), math.pi / 2, 0.2, 0.1)
    assert {shape.kind for shape in hits} == {"cordon"}
    assert not winter.collision.hits(5.0, 0.0, 0.0, 0.25, 0.2)


# --- trellis forms -------------------------------------------------------------------------


def wall_cover(world: VineyardWorld, height: float) -> tuple[float, float]:
    """Share of rays from the lane centre toward row +1 stopped by canopy, and the median
    distance from the row line at which they stop."""
    along = np.linspace(2.0, 18.0, 300)
    z = world.ground_height(along, 0.0) + height
    rays = np.c_[along, np.zeros_like(along), z, np.zeros_like(along), np.ones_like(along),
                 np.zeros_like(along)]
    material, depth = cast_materials(world, rays)
    canopy = material == Material.CANOPY
    return float(canopy.mean()), float(np.median(0.5 * world.spacing - depth[canopy]))


def test_a_hedge_is_fuller_than_a_trained_wall_of_the_same_density():
    shape = {"canopy_width": 0.6, "canopy_density": 0.5, "canopy_top": 2.0}
    wall = world_from({"row": {"spacing": 2.0}, "plants": shape})
    hedge = world_from({"row": {"spacing": 2.0}, "plants": {**shape, "trellis": "hedge"}})
    assert wall_cover(hedge, 1.2)[0] > wall_cover(wall, 1.2)[0] + 0.03
    assert wall_cover(hedge, 1.2)[0] > 0.9


def test_a_sprawl_is_wide_above_and_narrow_at_rover_height():
    sprawl = world_from({"row": {"spacing": 2.5}, "plants": {
        "trellis": "sprawl", "canopy_bottom": 0.7, "canopy_top": 2.1, "canopy_width": 1.0}})
    _, reach_low = wall_cover(sprawl, 0.85)
    _, reach_high = wall_cover(sprawl, 1.9)
    assert reach_high > reach_low + 0.15
    boxes = np.array([s.kind == "canopy" for s in sprawl.collision.box_shapes])
    assert np.median(sprawl.collision.box_half_extents[boxes, 1]) < 0.3
