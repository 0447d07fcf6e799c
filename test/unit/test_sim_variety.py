"""Vegetation variety in the simulated world, checked with the real ray caster: uneven vines,
leaning trunks, winter vines on their trellis, trellis forms, grass colours and a cover crop."""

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
        "grass": {"colour": "green", "weed_colour": "green", "cover_crop": {"density": 0.0}},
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


def test_grass_and_cover_crop_never_collide():
    bare = world_from({})
    grassy = world_from({"grass": {"density": 40, "max_height": 0.35, "weeds": 50,
                                   "cover_crop": {"density": 300, "height": 0.35}}})
    assert len(grassy.collision) == len(bare.collision)
    assert grassy.scene.triangle_count > bare.scene.triangle_count + 10_000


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


# --- grass, weeds and the cover crop -----------------------------------------------------------


def lane_hits(world: VineyardWorld, lateral: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Materials and heights above the ground that vertical rays meet over the lane."""
    along = np.random.default_rng(0).uniform(1.0, 19.0, len(lateral))
    material, depth = cast_materials(world, down_rays(np.c_[along, lateral]))
    hit = material != Material.NONE
    height = np.where(hit, 4.0 - depth, np.nan) - world.ground_height(along, lateral)
    return material, height


def seen_in_lane(world: VineyardWorld, count: int = 2000) -> np.ndarray:
    """Materials met by rays from 0.45 m up, looking 12 degrees down along the lane, as a
    level camera's rays meet the ground about 2 m ahead."""
    rng = np.random.default_rng(5)
    along, lateral = rng.uniform(1.0, 15.0, count), rng.uniform(-0.4, 0.4, count)
    z = world.ground_height(along, lateral) + 0.45
    pitch = math.radians(12.0)
    rays = np.c_[along, lateral, z, np.full(count, math.cos(pitch)), np.zeros(count),
                 np.full(count, -math.sin(pitch))]
    return cast_materials(world, rays)[0]


def test_grass_colourings_look_green_dry_or_flowering():
    lateral = np.random.default_rng(1).uniform(-0.5, 0.5, 3000)
    means, flowers = {}, {}
    for colouring in ("green", "dry", "flowering"):
        world = world_from({"grass": {"density": 60, "max_height": 0.3, "colour": colouring}})
        hits = world.cast(down_rays(np.c_[np.random.default_rng(2).uniform(1, 19, 3000),
                                          lateral]).astype(np.float32))
        index = np.flatnonzero(hits.hit)
        tags = world.tags(hits, index)
        colours = tags.colour[tags.material == Material.GRASS].astype(float)
        means[colouring] = colours.mean(axis=0)
        white = colours.min(axis=1) > 190
        purple = colours[:, 2] > colours[:, 1] + 40
        yellow = (colours[:, 0] > 190) & (colours[:, 1] > 160) & (colours[:, 2] < 100)
        flowers[colouring] = float(np.mean(white | purple | yellow))
    assert means["green"][1] > means["green"][0] + 30
    assert means["dry"][0] > means["dry"][1] > means["dry"][2] + 20
    assert flowers["green"] == flowers["dry"] == 0.0 and 0.01 < flowers["flowering"] < 0.3


def test_cover_crop_is_dense_tall_and_leaves_the_strip_under_the_vines_bare():
    settings = {"density": 300, "height": 0.35, "band": 0.7}
    world = world_from({"row": {"spacing": 2.0}, "grass": {"cover_crop": settings}})
    material, height = lane_hits(world, np.random.default_rng(3).uniform(-0.6, 0.6, 3000))
    grass = material == Material.GRASS
    assert np.nanmax(height[grass]) < 0.36 and np.nanquantile(height[grass], 0.9) > 0.15
    seen = np.mean(seen_in_lane(world) == Material.GRASS)
    assert seen > 0.5
    strip, _ = lane_hits(world, np.random.default_rng(4).uniform(0.75, 0.9, 1000))
    assert np.mean(strip == Material.GRASS) < 0.02
    sparse = world_from({"row": {"spacing": 2.0},
                         "grass": {"cover_crop": {**settings, "density": 60}}})
    assert np.mean(seen_in_lane(sparse) == Material.GRASS) < seen - 0.2


def test_cover_crop_costs_a_bounded_number_of_triangles():
    bare = world_from({"row": {"spacing": 1.8}})
    dense = world_from({"row": {"spacing": 1.8},
                        "grass": {"cover_crop": {"density": 300, "height": 0.35}}})
    added = dense.scene.triangle_count - bare.scene.triangle_count
    # 300 blades/m^2 over 28 m of driven lane and 40 % of that in each side lane.
    expected = 300 * 28.0 * 1.8 * (1.0 + 2 * 0.4)
    assert 0.9 * expected < added < 1.1 * expected
