"""Simulator world: scenario parsing and validation, geometry, ground truth, collisions."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from conftest import REPOSITORY
from vineyard_nav.sim.meshes import Material
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.terrain import Terrain
from vineyard_nav.sim.world import VineyardWorld

SCENARIOS = REPOSITORY / "config" / "scenarios"
REQUIRED = {
    "straight_1p5", "curved_1p5", "straight_2p5", "pergola_4", "narrow_right_lane",
    "missing_30", "slope_grass", "obstacle_in_row", "target_box", "misaligned_start",
}


@pytest.fixture(scope="module")
def straight() -> VineyardWorld:
    return VineyardWorld.build(Scenario())


@pytest.fixture(scope="module")
def curved() -> VineyardWorld:
    return VineyardWorld.build(Scenario.from_yaml(SCENARIOS / "curved_1p5.yaml"))


def down_ray(x: float, y: float, top: float = 5.0) -> np.ndarray:
    return np.array([[x, y, top, 0.0, 0.0, -1.0]], np.float32)


# --- scenarios -----------------------------------------------------------------------------


def test_every_required_scenario_file_parses_and_is_named_after_its_file():
    files = {path.stem: path for path in SCENARIOS.glob("*.yaml")}
    assert set(files) >= REQUIRED
    for stem, path in files.items():
        scenario = Scenario.from_yaml(path)
        assert scenario.name == stem
        assert scenario.rover in ("jackal", "husky")


def test_scenario_files_declare_what_the_evaluator_reads():
    assert Scenario.from_yaml(SCENARIOS / "narrow_right_lane.yaml").lane_mode == "right"
    assert Scenario.from_yaml(SCENARIOS / "misaligned_start.yaml").start.heading_deg == 30.0
    assert Scenario.from_yaml(SCENARIOS / "missing_30.yaml").plants.missing_fraction == 0.3
    assert Scenario.from_yaml(SCENARIOS / "pergola_4.yaml").pergola.enabled


def test_defaults_are_the_straight_1p5_row_and_round_trip_through_a_dict():
    scenario = Scenario()
    assert (scenario.row.shape, scenario.row.spacing, scenario.row.length) == ("straight", 1.5, 20)
    assert Scenario.from_dict({}) == scenario
    assert Scenario.from_dict(None) == scenario
    rebuilt = Scenario.from_dict(Scenario.from_yaml(SCENARIOS / "target_box.yaml").to_dict())
    assert rebuilt == Scenario.from_yaml(SCENARIOS / "target_box.yaml")


def test_numbers_and_nested_lists_are_converted():
    scenario = Scenario.from_dict(
        {"row": {"length": 12}, "plants": {"missing": [[1, 2], [-1, 3]]},
         "obstacles": [{"id": "b", "size": [0.2, 0.2, 0.3]}]}
    )
    assert scenario.row.length == 12.0 and isinstance(scenario.row.length, float)
    assert scenario.plants.missing == ((1, 2), (-1, 3))
    assert scenario.obstacles[0].size == (0.2, 0.2, 0.3)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"rwo": {}}, r"unknown key\(s\) \['rwo'\]"),
        ({"row": {"spacnig": 2.0}}, r"row: unknown key"),
        ({"row": {"spacing": "wide"}}, r"row.spacing must be a number"),
        ({"row": {"spacing": True}}, r"row.spacing must be a number"),
        ({"row": {"shape": "zigzag"}}, r"row.shape must be one of"),
        ({"row": {"spacing": 0.2}}, r"row.spacing must be within"),
        ({"row": {"shape": "arc", "arc_radius": 2.0}}, r"arc_radius"),
        ({"plants": {"canopy_bottom": 1.5, "canopy_top": 1.2}}, r"canopy_top must exceed"),
        ({"plants": {"missing_fraction": 1.0}}, r"missing_fraction"),
        ({"plants": {"missing": [[0, 3]]}}, r"row index 0"),
        ({"plants": {"missing": [[4, 3]]}}, r"exceeds row.rows_per_side"),
        ({"obstacles": {"id": "x"}}, r"obstacles must be a list"),
        ({"obstacles": [{"id": "x", "kind": "cone"}]}, r"kind must be one of"),
        ({"obstacles": [{"id": "a"}], "targets": [{"id": "a"}]}, r"ids must be unique"),
        ({"targets": [{"side": "middle"}]}, r"side must be one of"),
        ({"targets": [{"side": "left", "lateral": -0.4}]}, r"must lie on targets\[\].side"),
        ({"targets": [{"colour": "mauve"}]}, r"unknown colour"),
        ({"lane_mode": "middle"}, r"lane_mode must be one of"),
        ({"rover": "tractor"}, r"rover must be one of"),
        ({"start": {"offset": 0.9}}, r"start.offset must lie inside the lane"),
        ({"start": {"heading_deg": 120}}, r"heading_deg"),
        ({"camera": {"min_range": 7.0}}, r"min_range < max_range"),
        ({"seed": 1.5}, r"seed must be an integer"),
        ({"row": [1, 2]}, r"row must be a mapping"),
    ],
)
def test_invalid_scenarios_fail_with_the_field_named(data, message):
    with pytest.raises(ValueError, match=message):
        Scenario.from_dict(data)


def test_yaml_errors_name_the_file(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("row:\n  spacing: -1\n")
    with pytest.raises(ValueError, match=r"broken\.yaml: row\.spacing"):
        Scenario.from_yaml(path)


# --- geometry and ground truth ---------------------------------------------------------------


def test_straight_rows_bound_the_centre_line(straight):
    along = np.linspace(0.0, 20.0, 41)
    centre = straight.centre_line.point_at(along)
    left, right = straight.row_lines[1].point_at(along), straight.row_lines[-1].point_at(along)
    np.testing.assert_allclose(centre[:, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(left[:, 1], 0.75, atol=1e-9)
    np.testing.assert_allclose(right[:, 1], -0.75, atol=1e-9)
    np.testing.assert_allclose(straight.row_lines[2].point_at(along)[:, 1], 2.25, atol=1e-9)
    assert sorted(straight.row_lines) == [-2, -1, 1, 2]


def test_curved_centre_line_stays_midway_between_its_rows_and_swings(curved):
    along = np.linspace(0.0, 21.0, 43)
    points = curved.centre_line.point_at(along)
    _, to_left = curved.row_lines[1].project(points[:, 0], points[:, 1])
    _, to_right = curved.row_lines[-1].project(points[:, 0], points[:, 1])
    np.testing.assert_allclose(to_left, -0.75, atol=5e-3)
    np.testing.assert_allclose(to_right, 0.75, atol=5e-3)
    assert points[-1, 1] - points[0, 1] == pytest.approx(1.5, abs=0.01)
    assert np.ptp(curved.centre_line.heading_at(along)) > math.radians(5.0)
    length = np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1))
    assert length == pytest.approx(21.0, abs=0.05)


def test_arc_row_has_constant_radius_and_heading_equal_to_turned_angle():
    radius = 30.0
    world = VineyardWorld.build(Scenario.from_dict({"row": {"shape": "arc", "arc_radius": radius,
                                                            "length": 15.0}}))
    along = np.linspace(0.0, 15.0, 16)
    points = world.centre_line.point_at(along)
    np.testing.assert_allclose(np.hypot(points[:, 0], points[:, 1] - radius), radius, atol=1e-6)
    np.testing.assert_allclose(world.centre_line.heading_at(along[:-1] + 0.01),
                               (along[:-1] + 0.01) / radius, atol=2e-3)
    inner = world.row_lines[1].point_at(np.linspace(0.0, 10.0, 5))
    np.testing.assert_allclose(np.hypot(inner[:, 0], inner[:, 1] - radius), radius - 0.75,
                               atol=1e-3)


@pytest.mark.parametrize("world_name", ["straight", "curved"])
def test_lateral_offset_progress_and_heading_of_a_known_point(world_name, request):
    world = request.getfixturevalue(world_name)
    along, lateral = 7.3, 0.31
    normal = world.centre_line.normal_at(along)
    x, y = world.centre_line.point_at(along) + lateral * normal
    assert world.lateral_offset(x, y) == pytest.approx(lateral, abs=1e-6)
    assert world.progress(x, y) == pytest.approx(along, abs=1e-6)
    assert world.row_heading(x, y) == pytest.approx(world.centre_line.heading_at(along), abs=1e-3)
    assert world.lateral_offset(x, y, "right") == pytest.approx(lateral + 0.375, abs=1e-6)
    assert world.lateral_offset(x, y, "left") == pytest.approx(lateral - 0.375, abs=1e-6)
    heading = float(world.centre_line.heading_at(along))
    assert world.heading_error(x, y, heading + 0.2) == pytest.approx(0.2, abs=1e-3)


def test_paper_offset_matches_perpendicular_offset_on_straight_rows_only(straight, curved):
    assert straight.paper_lateral_offset(5.0, 0.2) == pytest.approx(0.2)
    assert straight.paper_lateral_offset(5.0, 0.2, "right") == pytest.approx(0.575)
    # On the S-curve's steepest part the vertical distance exceeds the perpendicular one.
    x, y = curved.centre_line.point_at(10.5) + 0.5 * curved.centre_line.normal_at(10.5)
    paper, perpendicular = curved.paper_lateral_offset(x, y), curved.lateral_offset(x, y)
    assert paper > perpendicular + 1e-3
    assert paper == pytest.approx(perpendicular, abs=0.02)


def test_start_pose_and_goal_follow_the_scenario():
    world = VineyardWorld.build(Scenario.from_yaml(SCENARIOS / "misaligned_start.yaml"))
    start = world.start_pose()
    assert (start.x, start.y) == pytest.approx((1.0, -0.15))
    assert start.yaw == pytest.approx(math.radians(30.0))
    np.testing.assert_allclose(world.goal(), [20.5, 0.0], atol=1e-9)
    np.testing.assert_allclose(world.goal("right"), [20.5, -0.375], atol=1e-9)


def test_plants_stand_on_their_row_lines_and_missing_ones_are_missing():
    full = VineyardWorld.build(Scenario())
    scenario = Scenario.from_yaml(SCENARIOS / "missing_30.yaml")
    gappy = VineyardWorld.build(scenario)
    for plant in full.plants:
        _, distance = full.row_lines[plant.row].project(plant.x, plant.y)
        assert abs(distance) < 0.1
    assert len(full.plants) == 4 * 19
    kept = len(gappy.plants) / len(full.plants)
    assert 0.55 < kept < 0.82
    present = {(plant.row, plant.index) for plant in gappy.plants}
    assert not present & set(scenario.plants.missing)


def test_same_seed_same_world_other_seed_other_world():
    first = VineyardWorld.build(Scenario(seed=3))
    again = VineyardWorld.build(Scenario(seed=3))
    other = VineyardWorld.build(Scenario(seed=4))
    assert [p.x for p in first.plants] == [p.x for p in again.plants]
    assert [p.x for p in first.plants] != [p.x for p in other.plants]
    assert first.scene.triangle_count == again.scene.triangle_count


def test_obstacles_and_targets_keep_ids_and_row_positions():
    world = VineyardWorld.build(Scenario.from_yaml(SCENARIOS / "obstacle_in_row.yaml"))
    box = world.object_pose("box_8m")
    assert (box.x, box.y) == pytest.approx((8.0, 0.3))
    targets = VineyardWorld.build(Scenario.from_yaml(SCENARIOS / "target_box.yaml"))
    red, orange = targets.object_pose("fruit_box_red"), targets.object_pose("fruit_box_orange")
    assert 0.3 < red.y < 0.75 - 0.175 and -0.75 + 0.175 < orange.y < -0.3
    assert red.colour[0] > 2 * red.colour[1] and red.size == (0.5, 0.35, 0.3)
    kinds = {shape.kind for shape in (*targets.collision.circle_shapes,
                                      *targets.collision.box_shapes)}
    assert kinds == {"trunk", "canopy", "post", "target"}
    with pytest.raises(KeyError):
        world.object_pose("nothing")


def test_rays_report_the_material_they_hit(straight):
    lane = straight.cast(down_ray(5.0, 0.0))
    assert lane.depth[0] == pytest.approx(5.0, abs=1e-4)
    assert straight.tags(lane, np.array([0])).material[0] == Material.GROUND
    plant = straight.plants[10]
    sideways = np.array([[plant.x, 0.0, 1.2, 0.0, math.copysign(1.0, plant.y), 0.0]], np.float32)
    hits = straight.cast(sideways)
    assert hits.hit[0]
    tags = straight.tags(hits, np.array([0]))
    assert tags.material[0] in (Material.CANOPY, Material.TRUNK)
    assert straight.object_names[tags.object_index[0]].startswith("plant_")
    up = straight.cast(np.array([[5.0, 0.0, 0.5, 0.0, 0.0, 1.0]], np.float32))
    assert not up.hit[0]


def test_pergola_roof_covers_the_lane():
    world = VineyardWorld.build(Scenario.from_yaml(SCENARIOS / "pergola_4.yaml"))
    xs = np.linspace(1.0, 19.0, 50)
    rays = np.zeros((50, 6), np.float32)
    rays[:, 0], rays[:, 2], rays[:, 5] = xs, 0.5, 1.0
    hits = world.cast(rays)
    assert hits.hit.mean() > 0.7
    hit_rays = np.flatnonzero(hits.hit)
    assert set(world.tags(hits, hit_rays).material) == {Material.PERGOLA}
    assert np.all((hits.depth[hit_rays] > 1.6) & (hits.depth[hit_rays] < 2.3))


def test_terrain_slope_roll_and_bump_height():
    settings = Scenario.from_yaml(SCENARIOS / "slope_grass.yaml").terrain
    plane = Terrain.from_settings(dataclasses.replace(settings, bump_height=0.0),
                                  np.random.default_rng(0))
    assert plane.height(1.0, 0.0) - plane.height(0.0, 0.0) == pytest.approx(math.tan(
        math.radians(4.0)))
    assert plane.height(0.0, 1.0) - plane.height(0.0, 0.0) == pytest.approx(math.tan(
        math.radians(5.0)))
    bumpy = Terrain.from_settings(dataclasses.replace(settings, slope_deg=0.0,
                                                      cross_slope_deg=0.0),
                                  np.random.default_rng(0))
    grid = np.meshgrid(np.linspace(0, 30, 120), np.linspace(-5, 5, 40))
    heights = bumpy.height(*grid)
    assert 0.3 * settings.bump_height < np.std(heights) < 0.8 * settings.bump_height
    world = VineyardWorld.build(Scenario.from_yaml(SCENARIOS / "slope_grass.yaml"))
    hits = world.cast(down_ray(6.0, 0.2, top=10.0))
    assert 10.0 - hits.depth[0] == pytest.approx(world.ground_height(6.0, 0.2), abs=0.13)
