"""Blocks of several lanes, rows of different lengths and headlands bounded by a hedge or a
fence; and the existing single-lane worlds, built exactly as before."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import REPOSITORY
from vineyard_nav.sim.meshes import Material
from vineyard_nav.sim.rover import Rover
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.sim.world import Pose2D, VineyardWorld

SCENARIOS = REPOSITORY / "config" / "scenarios"

# Fingerprints of the scenario files that existed before blocks, people and lidar rovers, as
# that code built them: triangles, plants, sum of plant x and y, and the first camera frame
# (valid points and their mean in the optical frame).
BEFORE = {
    "curved_1p5": (81702, 80, (832.238727, 59.847733), 86565, (-0.01331, 0.0362, 1.76049)),
    "misaligned_start": (77070, 76, (753.725122, 0.178761), 84439, (0.18796, 0.04128, 1.66044)),
    "missing_30": (61902, 59, (597.920149, -0.557433), 86622, (-0.03436, 0.04215, 1.66285)),
    "narrow_right_lane": (70008, 84, (839.201362, 0.132271), 79759,
                          (-0.01809, 0.01542, 2.00761)),
    "obstacle_in_row": (76858, 76, (751.673402, 0.101844), 86395, (-0.01229, 0.05012, 1.68559)),
    "pergola_4": (96732, 68, (651.555668, 0.44476), 82246, (0.00625, -0.24547, 2.60789)),
    "slope_grass": (103383, 76, (753.204752, 0.069622), 86412, (-0.05177, 0.05222, 1.62519)),
    "straight_1p5": (76686, 76, (751.86609, 0.055895), 87295, (-0.02257, 0.0341, 1.70597)),
    "straight_2p5": (69432, 84, (840.736562, -0.416038), 85738, (0.00482, -0.01793, 2.0776)),
    "target_box": (75942, 76, (752.300492, 0.401747), 87986, (0.01055, 0.04101, 1.6745)),
}


@pytest.mark.parametrize("name", sorted(BEFORE))
def test_existing_scenarios_build_the_same_world_and_first_frame(name):
    triangles, plants, plant_sum, points, point_mean = BEFORE[name]
    simulation = Simulation.from_scenario(Scenario.from_yaml(SCENARIOS / f"{name}.yaml"))
    world = simulation.world
    assert world.scene.triangle_count == triangles
    assert len(world.plants) == plants
    xs, ys = (np.array([getattr(p, axis) for p in world.plants]) for axis in "xy")
    assert (xs.sum(), ys.sum()) == pytest.approx(plant_sum, abs=1e-5)
    frame = simulation.capture()
    # Exact on one machine; a few pixels of slack for another CPU's floating point.
    assert len(frame.points) == pytest.approx(points, abs=20)
    np.testing.assert_allclose(frame.points.mean(axis=0), point_mean, atol=2e-4)
    assert world.lane_indices == (0,) and world.boundaries == ()


@pytest.fixture(scope="module")
def block() -> VineyardWorld:
    return VineyardWorld.build(Scenario.from_dict({
        "seed": 4, "row": {"spacing": 2.0, "length": 16.0},
        "block": {"lanes_left": 2, "lanes_right": 1, "row_end_offsets": [[2, -3.0], [-2, 1.0]]},
        "headland": {"depth": 5.0, "boundary": "hedge", "start_boundary": True},
    }))


def test_a_single_lane_world_has_lane_zero_only(request):
    world = VineyardWorld.build(Scenario())
    assert world.lane_indices == (0,)
    assert world.lane_centre_line(0) is world.lane_centre_line() is world.centre_line
    assert world.lane_rows(0) == (-1, 1)
    np.testing.assert_allclose(world.lane_start(0), (0.0, 0.0))
    np.testing.assert_allclose(world.lane_end(0), (20.0, 0.0))
    np.testing.assert_allclose(world.goal(), (20.5, 0.0))
    np.testing.assert_allclose(world.lane_centre_line("left").point_at(5.0), (5.0, 0.375))
    assert world.lane_at(5.0, 0.7) == 0 and world.lane_at(5.0, 0.8) is None
    with pytest.raises(KeyError, match="no lane 1"):
        world.lane(1)


def test_a_block_has_the_rows_that_bound_every_lane(block):
    assert block.lane_indices == (-1, 0, 1, 2)
    assert sorted(block.row_lines) == [-2, -1, 1, 2, 3]
    along = np.linspace(0.0, 12.0, 7)
    for lane in block.lane_indices:
        centre = block.lane_centre_line(lane, "centre").point_at(along)
        np.testing.assert_allclose(centre[:, 1], 2.0 * lane, atol=1e-9)
        right, left = block.lane_rows(lane)
        assert left - right in (1, 2) and (right, left) == block.lane(lane).rows
        for row, side in ((right, -1.0), (left, 1.0)):
            np.testing.assert_allclose(block.row_lines[row].point_at(along)[:, 1],
                                       2.0 * lane + side, atol=1e-9)
        assert block.lane_at(8.0, 2.0 * lane + 0.9) == lane
        assert block.lateral_offset(8.0, 2.0 * lane + 0.3, "centre", lane=lane) == (
            pytest.approx(0.3))
    assert block.lane_at(8.0, 5.1) is None and block.lane_at(8.0, -3.1) is None
    # Half lanes of other lanes and the scenario's mode apply as on lane 0.
    np.testing.assert_allclose(block.lane_centre_line(1, "right").point_at(3.0), (3.0, 1.5))
    assert {plant.row for plant in block.plants} == {-2, -1, 1, 2, 3}


def test_rows_end_where_their_offsets_say_and_lanes_end_with_their_longer_row(block):
    last = {row: max(p.along for p in block.plants if p.row == row) for row in block.row_lines}
    assert block.row_end(2) == pytest.approx(13.0) and block.row_end(-2) == pytest.approx(17.0)
    assert block.row_end(1) == pytest.approx(16.0)
    for row, end in last.items():
        assert block.row_end(row) - 1.1 - 0.2 < end <= block.row_end(row) + 0.2
    np.testing.assert_allclose(block.lane_end(1), (16.0, 2.0))   # rows 1 (16 m) and 2 (13 m)
    np.testing.assert_allclose(block.lane_end(-1), (17.0, -2.0))  # rows -2 (17 m) and -1
    np.testing.assert_allclose(block.lane_start(2), (0.0, 4.0))
    assert block.lane_progress(10.0, 4.1, 2) == pytest.approx(10.0)
    posts = {shape.object_id for shape in block.collision.circle_shapes
             if shape.kind == "post"}
    assert {"post_+2_end", "post_-2_end", "post_+3_start"} <= posts


def test_jittered_row_ends_differ_within_the_jitter_and_follow_the_seed():
    def ends(seed: int) -> dict[int, float]:
        world = VineyardWorld.build(Scenario.from_dict({
            "seed": seed, "block": {"lanes_left": 1, "row_length_jitter": 2.0}}))
        return {row: world.row_end(row) for row in world.row_lines}

    first = ends(3)
    assert all(18.0 <= end <= 22.0 for end in first.values())
    assert np.ptp(list(first.values())) > 0.5
    assert ends(3) == first and ends(4) != first


def test_ground_covers_the_block_and_its_headlands(block):
    xs, ys = np.meshgrid(np.linspace(-5.5, 22.5, 57), np.linspace(-4.4, 6.4, 28))
    rays = np.zeros((xs.size, 6), np.float32)
    rays[:, 0], rays[:, 1], rays[:, 2], rays[:, 5] = xs.ravel(), ys.ravel(), 6.0, -1.0
    hits = block.cast(rays)
    assert hits.hit.all()
    headland = (xs.ravel() > 17.5) & (xs.ravel() < 21.5)
    tags = block.tags(hits, np.flatnonzero(headland))
    assert set(tags.material) == {Material.GROUND}


def test_the_headland_runs_round_the_block_so_a_lane_past_the_last_row_is_on_ground(block):
    """A turn that looks for a lane past the outer rows (at y -3 and +5 m here) sees ground
    there for the headland's depth, as it does past the row ends."""
    xs, ys = np.meshgrid(np.linspace(0.0, 16.0, 9), np.r_[np.linspace(-9.4, -5.0, 4),
                                                           np.linspace(7.0, 11.4, 4)])
    rays = np.zeros((xs.size, 6), np.float32)
    rays[:, 0], rays[:, 1], rays[:, 2], rays[:, 5] = xs.ravel(), ys.ravel(), 6.0, -1.0
    hits = block.cast(rays)
    assert hits.hit.all()
    assert set(block.tags(hits, np.arange(xs.size)).material) == {Material.GROUND}


def test_a_hedge_is_a_dense_wall_past_the_furthest_row_end(block):
    far = 17.0 + 5.0  # the longest row ends at 17 m
    (hedge_far,) = [b for b in block.boundaries if b.object_id == "hedge_far"]
    assert hedge_far.along == pytest.approx(far) and hedge_far.kind == "hedge"
    assert hedge_far.distance(far - 3.0, 1.0) == pytest.approx(3.0)
    assert hedge_far.distance(far, 8.5) == pytest.approx(2.0)  # past its end at 6.5 m
    heights = np.linspace(0.15, 1.6, 12)
    lateral = np.linspace(-4.0, 6.0, 21)
    grid_z, grid_y = np.meshgrid(heights, lateral)
    rays = np.zeros((grid_z.size, 6), np.float32)
    rays[:, 0], rays[:, 1], rays[:, 2], rays[:, 3] = far - 3.0, grid_y.ravel(), grid_z.ravel(), 1
    hits = block.cast(rays)
    assert hits.hit.all()
    tags = block.tags(hits, np.arange(len(rays)))
    assert set(tags.material) == {Material.HEDGE}
    assert np.all(np.abs(hits.depth - 3.0) < 0.5)
    above = rays.copy()
    above[:, 2] = 2.1
    assert not block.cast(above).hit.any()
    assert {b.object_id for b in block.boundaries} == {"hedge_far", "hedge_start"}


@pytest.mark.parametrize("boundary", ["hedge", "fence"])
def test_driving_into_the_boundary_is_a_collision(boundary):
    world = VineyardWorld.build(Scenario.from_dict({
        "row": {"length": 10.0}, "headland": {"depth": 3.0, "boundary": boundary}}))
    rover = Rover.in_world(world, pose=Pose2D(11.0, 0.0, 0.0))
    now = 0.0
    for _ in range(200):
        now += 0.05
        state = rover.step(0.5, 0.0, 0.05, now)
        if state.collision:
            break
    assert rover.collided_with == {f"{boundary}_far"}
    half_length = 0.5 * rover.spec.length
    assert state.x == pytest.approx(13.0 - half_length, abs=0.45)


def test_the_camera_sees_the_fence_posts_from_the_headland():
    scenario = Scenario.from_dict({"row": {"length": 10.0},
                                   "headland": {"depth": 3.0, "boundary": "fence"}})
    simulation = Simulation.from_scenario(scenario)
    simulation.rover.reset(Pose2D(11.0, 0.3, 0.0))
    frame = simulation.capture()
    assert np.count_nonzero(frame.material == Material.FENCE) > 100


def test_curved_blocks_keep_their_lanes_parallel():
    world = VineyardWorld.build(Scenario.from_dict({
        "row": {"shape": "s_curve", "length": 21.0, "s_curve_amplitude": 1.5, "spacing": 1.8},
        "block": {"lanes_left": 1}}))
    inner = world.lane_centre_line(1, "centre")
    points = inner.point_at(np.linspace(0.0, world.lane(1).end, 30))
    _, lateral = world.centre_line.project(points[:, 0], points[:, 1])
    np.testing.assert_allclose(lateral, 1.8, atol=5e-3)
    assert world.lane(1).end == pytest.approx(21.0, abs=0.1)
    assert math.hypot(*(world.lane_end(1) - world.lane_end(0))) == pytest.approx(1.8, abs=0.01)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"headland": {"depth": 2.0}}, r"headland.depth"),
        ({"headland": {"boundary": "wall"}}, r"headland.boundary must be one of"),
        ({"headland": {"start_boundary": True}}, r"start_boundary needs"),
        ({"headland": {"boundary": "hedge", "hedge_height": 3.0}}, r"hedge_height"),
        ({"block": {"lanes_left": -1}}, r"block.lanes_left"),
        ({"block": {"row_end_offsets": [[5, 1.0]]}}, r"row 5 is not in the block"),
        ({"block": {"row_end_offsets": [[1, 1.0], [1, 2.0]]}}, r"listed twice"),
        ({"block": {"row_length_jitter": 12.0}}, r"row_length_jitter"),
        ({"row": {"shape": "arc", "arc_radius": 10.0, "length": 10.0},
          "block": {"lanes_left": 8}}, r"outermost row offset"),
        ({"headland": {"boundary": "hedge", "start_boundary": True}, "start": {"along": -3.0}},
         r"inside the start-end boundary"),
        ({"plants": {"missing": [[4, 1]]}, "block": {"lanes_left": 2}}, r"exceeds"),
    ],
)
def test_invalid_blocks_and_headlands_fail_with_the_field_named(data, message):
    with pytest.raises(ValueError, match=message):
        Scenario.from_dict(data)
    Scenario.from_dict({"plants": {"missing": [[3, 1]]}, "block": {"lanes_left": 2}})
