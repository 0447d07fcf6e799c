"""The scenario files for people, sensor faults, the lidar rover and multi-row missions
describe the worlds they say they do."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import REPOSITORY
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.sim.world import VineyardWorld

SCENARIOS = REPOSITORY / "config" / "scenarios"
NEW = ("person_steps_out", "sensor_blackout", "crate_in_headland", "lidar_off_heading",
       "turn_left_2m", "turn_right_husky", "serpentine_4", "headland_skip", "curved_block")


def load(name: str) -> Scenario:
    return Scenario.from_yaml(SCENARIOS / f"{name}.yaml")


@pytest.mark.parametrize("name", NEW)
def test_each_file_is_named_after_itself_and_explains_itself(name):
    text = (SCENARIOS / f"{name}.yaml").read_text()
    assert text.startswith("# ")
    scenario = load(name)
    assert scenario.name == name and scenario.description
    assert Scenario.from_dict(scenario.to_dict()) == scenario


def test_the_person_steps_out_a_metre_ahead_stands_and_goes_back_through_the_gap():
    scenario = load("person_steps_out")
    simulation = Simulation.from_scenario(scenario)
    world = simulation.world
    worker = world.people.person("worker")
    now, arrived, gaps, lateral = 0.0, None, [], []
    while now < 40.0:
        now += 0.02
        simulation.step(0.4, 0.0, 0.02, now)  # the paper's top speed, no braking
        if worker.triggered_at is not None:
            lateral.append((now - worker.triggered_at, worker.y))
        if arrived is None and abs(worker.y) < 1e-9:
            arrived = now
            state = simulation.rover.state
            gaps.append(simulation.world.people.clearance(
                worker, state.x, state.y, state.yaw, 0.5 * simulation.rover.spec.length,
                0.5 * simulation.rover.spec.width))
        if simulation.rover.state.collision:
            break
    assert gaps and gaps[0] == pytest.approx(1.0, abs=0.15)
    standing = [y for elapsed, y in lateral if 1.5 <= elapsed <= 5.5]
    assert standing and np.allclose(standing, 0.0)
    # A rover that does not stop runs into the worker.
    assert simulation.rover.collided_with == {"worker"}
    # The worker walks through the gap the missing vine leaves in the left row.
    left_row = [p for p in world.plants if p.row == 1]
    assert min(abs(p.x - worker.path.points[0][0]) for p in left_row) > 0.9


def test_the_person_gets_away_from_a_rover_that_stops():
    simulation = Simulation.from_scenario(load("person_steps_out"))
    worker = simulation.world.people.person("worker")
    now = 0.0
    while now < 30.0:
        now += 0.05
        stop = worker.triggered_at is not None
        simulation.step(0.0 if stop else 0.4, 0.0, 0.05, now)
    assert not simulation.rover.collided_with
    assert (worker.x, worker.y) == pytest.approx((14.9, 1.4))
    assert 1.0 < simulation.person_clearances()["worker"] < 2.0


def test_sensor_blackout_is_the_plain_straight_row():
    scenario = load("sensor_blackout")
    assert (scenario.row.shape, scenario.row.spacing, scenario.rover) == ("straight", 1.5,
                                                                          "jackal")
    assert not scenario.obstacles and not scenario.people and scenario.sensor == "camera"


def test_the_crate_stands_on_the_exit_line_past_the_goal():
    world = VineyardWorld.build(load("crate_in_headland"))
    crate = world.object_pose("crate")
    assert (crate.x, crate.y) == pytest.approx((21.5, 0.0))
    assert crate.size == (0.4, 0.4, 0.5)
    assert world.goal()[0] < crate.x - 0.5 * crate.size[0]
    assert {shape.object_id for shape in world.collision.box_shapes} >= {"crate"}


def test_the_lidar_rover_starts_off_heading_with_its_mast():
    scenario = load("lidar_off_heading")
    assert (scenario.sensor, scenario.rover, scenario.row.spacing) == ("lidar", "husky", 2.5)
    simulation = Simulation.from_scenario(scenario)
    np.testing.assert_allclose(simulation.lidar.lidar_to_base[:3, 3], (0.0, 0.0, 1.5))
    assert simulation.world.start_pose().yaw == pytest.approx(math.radians(12.0))
    assert simulation.scan().x.shape == (16, 1800)


@pytest.mark.parametrize(
    ("name", "rover", "spacing", "lanes", "boundaries", "depth"),
    [
        ("turn_left_2m", "jackal", 2.0, (0, 1, 2), {"hedge_far"}, 5.0),
        ("turn_right_husky", "husky", 2.5, (-2, -1, 0), {"fence_far"}, 6.0),
        ("serpentine_4", "jackal", 1.8, (0, 1, 2, 3), {"hedge_far", "hedge_start"}, 5.0),
        ("headland_skip", "jackal", 1.5, (0, 1, 2), set(), 5.0),
        ("curved_block", "jackal", 1.5, (0, 1), {"hedge_far"}, 5.0),
    ],
)
def test_the_multi_row_worlds(name, rover, spacing, lanes, boundaries, depth):
    scenario = load(name)
    world = VineyardWorld.build(scenario)
    assert (scenario.rover, world.spacing, world.lane_indices) == (rover, spacing, lanes)
    assert {b.object_id for b in world.boundaries} == boundaries
    for boundary in world.boundaries:
        expected = world.layout.far_end + depth if boundary.object_id.endswith("far") else -depth
        assert boundary.along == pytest.approx(expected)
    for lane in lanes:
        right, left = world.lane_rows(lane)
        assert {plant.row for plant in world.plants} >= {right, left}
        end = world.lane_end(lane)
        assert world.lane_at(*world.lane_centre_line(lane, "centre").point_at(5.0)) == lane
        assert world.lane_at(*end) == lane
    if name == "curved_block":
        assert scenario.row.shape == "s_curve"
    if name == "headland_skip":
        np.testing.assert_allclose(world.lane_start(2), (0.0, 3.0))
    if name in ("turn_right_husky", "serpentine_4"):
        assert np.ptp(list(world.layout.row_ends.values())) > 0.5
