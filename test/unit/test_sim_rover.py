"""Simulated rover: kinematics, limits, lag, command timeout, collisions, terrain pose, log."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vineyard_nav.sim.collision import CollisionShapes, Shape
from vineyard_nav.sim.rover import HUSKY, JACKAL, Rover, rover_spec
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.terrain import Terrain
from vineyard_nav.sim.world import Pose2D, VineyardWorld

IDEAL = dataclasses.replace(JACKAL, time_constant=0.0, max_acceleration=1e6,
                            max_yaw_acceleration=1e6)
DT = 0.05


def drive(rover: Rover, v: float, omega: float, seconds: float, start: float = 0.0):
    """Send the same command every step, as a controller at 20 Hz would."""
    steps = round(seconds / DT)
    for index in range(steps):
        rover.step(v, omega, DT, start + (index + 1) * DT)
    return rover.state


def plane(slope_deg: float = 0.0, cross_slope_deg: float = 0.0) -> Terrain:
    return Terrain(math.radians(slope_deg), math.radians(cross_slope_deg), np.zeros((0, 2)),
                   np.zeros(0), np.zeros(0))


def test_straight_and_circular_motion_follow_the_unicycle_model():
    rover = Rover(IDEAL)
    state = drive(rover, 0.5, 0.0, 4.0)
    assert (state.x, state.y, state.yaw) == pytest.approx((2.0, 0.0, 0.0), abs=1e-9)
    rover = Rover(IDEAL)
    steps, period = 200, 2.0 * math.pi  # half a circle of radius 1 m takes 2 pi s at 0.5 rad/s
    for index in range(steps):
        state = rover.step(0.5, 0.5, period / steps, (index + 1) * period / steps)
    assert (state.x, state.y) == pytest.approx((0.0, 2.0), abs=1e-3)
    assert abs(state.yaw) == pytest.approx(math.pi, abs=1e-6)


def test_commands_are_clipped_to_the_platform_limits():
    jackal = drive(Rover(IDEAL), 5.0, -9.0, 1.0)
    assert (jackal.v, jackal.omega) == pytest.approx((2.0, -4.0))
    husky_ideal = dataclasses.replace(HUSKY, time_constant=0.0, max_acceleration=1e6,
                                      max_yaw_acceleration=1e6)
    husky = drive(Rover(husky_ideal), -3.0, 3.0, 1.0)
    assert (husky.v, husky.omega) == pytest.approx((-1.0, 1.0))


def test_acceleration_is_limited():
    rover = Rover(dataclasses.replace(JACKAL, time_constant=0.0))
    state = drive(rover, 1.0, 2.0, 0.2)
    assert state.v == pytest.approx(JACKAL.max_acceleration * 0.2, rel=1e-6)
    assert state.omega == pytest.approx(JACKAL.max_yaw_acceleration * 0.2, rel=1e-6)
    state = drive(rover, 1.0, 2.0, 1.0, start=0.2)
    assert (state.v, state.omega) == pytest.approx((1.0, 2.0))


def test_first_order_lag_reaches_63_percent_after_one_time_constant():
    spec = dataclasses.replace(JACKAL, time_constant=0.2, max_acceleration=1e6)
    rover = Rover(spec)
    state = drive(rover, 1.0, 0.0, 0.2)
    assert state.v == pytest.approx(1.0 - math.exp(-1.0), abs=0.01)


def test_rover_brakes_to_a_stop_when_commands_time_out():
    rover = Rover(dataclasses.replace(JACKAL, time_constant=0.0))
    drive(rover, 1.0, 0.0, 1.0)
    assert rover.state.v == pytest.approx(1.0)
    rover.step(None, None, 0.4, 1.4)  # last command 0.4 s old: still followed
    assert rover.state.v == pytest.approx(1.0)
    rover.step(None, None, 0.3, 1.7)  # 0.2 s past the timeout: braking at the limit
    assert rover.state.v == pytest.approx(1.0 - 0.2 * JACKAL.max_acceleration, abs=0.02)
    rover.step(None, None, 1.0, 2.7)
    assert rover.state.v == 0.0
    # A command stamped long ago is stale on arrival.
    rover.step(1.0, 0.0, 0.5, 3.2, command_time=2.0)
    assert rover.state.v == 0.0


def test_driving_into_a_trunk_stops_the_rover_and_names_the_trunk():
    trunk = CollisionShapes.build([(2.0, 0.0, 0.04, Shape("plant_+1_003", "trunk"))], [])
    rover = Rover(IDEAL, obstacles=trunk)
    state = drive(rover, 0.5, 0.0, 6.0)
    assert state.x == pytest.approx(2.0 - 0.04 - JACKAL.length / 2, abs=0.03)
    assert state.v == 0.0
    assert rover.collided_with == {"plant_+1_003"}
    log = rover.log_array()
    assert log["collision"].any() and not log["collision"][0]


def test_box_collisions_respect_both_orientations():
    along_x = CollisionShapes.build([], [(0.0, 0.4, 0.3, 0.05, 0.0, Shape("b", "box"))])
    along_y = CollisionShapes.build([], [(0.0, 0.4, 0.3, 0.05, math.pi / 2, Shape("b", "box"))])
    assert Rover(JACKAL, obstacles=along_x).footprint_hits(0.0, 0.0, 0.0) == []
    assert [s.object_id for s in Rover(JACKAL, obstacles=along_y).footprint_hits(0, 0, 0)] == [
        "b"]
    ahead = CollisionShapes.build([], [(0.24, 0.0, 0.01, 0.01, 0.0, Shape("c", "box"))])
    rover = Rover(JACKAL, obstacles=ahead)
    assert len(rover.footprint_hits(0.0, 0.0, 0.0)) == 1  # nose reaches x = 0.254
    assert rover.footprint_hits(0.0, 0.0, math.pi / 2) == []  # side reaches x = 0.215


def test_oriented_box_test_agrees_with_dense_sampling():
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41)), -1).reshape(-1, 2)

    def samples(x, y, yaw, half):
        rotation = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        return (grid * half) @ rotation.T + (x, y)

    def contains(points, x, y, yaw, half):
        local = (points - (x, y)) @ np.array([[math.cos(yaw), -math.sin(yaw)],
                                              [math.sin(yaw), math.cos(yaw)]])
        return bool(np.any(np.all(np.abs(local) <= half, axis=1)))

    disagreements = 0
    for _ in range(150):
        x, y, yaw = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-3, 3)
        half = rng.uniform(0.05, 0.4, 2)
        shapes = CollisionShapes.build([], [(x, y, half[0], half[1], yaw, Shape("b", "box"))])
        found = bool(shapes.hits(0.0, 0.0, 0.3, 0.25, 0.2))
        own = np.array([0.25, 0.2])
        sampled = contains(samples(x, y, yaw, half), 0.0, 0.0, 0.3, own) or contains(
            samples(0.0, 0.0, 0.3, own), x, y, yaw, half)
        disagreements += found != sampled
    assert disagreements <= 2  # sampling can miss a sliver-thin overlap


def test_driving_sideways_in_the_vineyard_hits_a_plant():
    world = VineyardWorld.build(Scenario())
    rover = Rover.in_world(world, IDEAL, Pose2D(5.5, 0.0, math.pi / 2))
    drive(rover, 0.3, 0.0, 4.0)
    assert rover.state.collision
    assert all(name.startswith("plant_+1_") for name in rover.collided_with)
    assert rover.state.y < 0.75


def test_cross_slope_rolls_and_slope_pitches_the_base():
    cross = Rover(JACKAL, terrain=plane(cross_slope_deg=5.0))
    cross.reset(Pose2D(3.0, 0.0, 0.0))
    assert math.degrees(cross.state.roll) == pytest.approx(5.0, abs=0.05)
    assert math.degrees(cross.state.pitch) == pytest.approx(0.0, abs=0.05)
    cross.reset(Pose2D(3.0, 0.0, math.pi))
    assert math.degrees(cross.state.roll) == pytest.approx(-5.0, abs=0.05)
    uphill = Rover(JACKAL, terrain=plane(slope_deg=4.0))
    uphill.reset(Pose2D(2.0, 0.0, 0.0))
    assert math.degrees(uphill.state.pitch) == pytest.approx(-4.0, abs=0.05)  # nose up
    assert uphill.state.z == pytest.approx(2.0 * math.tan(math.radians(4.0)))
    base = uphill.base_to_world()
    assert base[2, 0] == pytest.approx(math.sin(math.radians(4.0)), abs=1e-6)


def test_bumps_move_the_camera_height_and_attitude():
    world = VineyardWorld.build(Scenario.from_dict({"terrain": {"bump_height": 0.1}}))
    rover = Rover.in_world(world, IDEAL)
    drive(rover, 1.0, 0.0, 5.0)
    log = rover.log_array()
    assert len(log) == 1 + round(5.0 / DT)
    assert log["x"][-1] == pytest.approx(world.start_pose().x + 5.0, abs=0.1)
    rolls = []
    for x in np.linspace(1.0, 15.0, 30):
        rover.reset(Pose2D(float(x), 0.0, 0.0))
        rolls.append(rover.state.roll)
    assert np.ptp(rolls) > math.radians(1.0)


def test_presets_and_scenario_rover_type():
    assert rover_spec("husky") is HUSKY and rover_spec("jackal") is JACKAL
    assert (JACKAL.length, JACKAL.width, HUSKY.length, HUSKY.width) == (0.508, 0.430, 0.990,
                                                                       0.670)
    assert 0.4 <= JACKAL.camera_mount.z <= 0.6 and 0.4 <= HUSKY.camera_mount.z <= 0.6
    assert HUSKY.camera_mount.pitch > 0.0  # pitched down (ROS: positive pitch is nose down)
    with pytest.raises(ValueError, match="unknown rover"):
        rover_spec("tractor")
    world = VineyardWorld.build(Scenario.from_dict({"rover": "husky"}))
    assert Rover.in_world(world).spec is HUSKY
    with pytest.raises(ValueError, match="dt must be positive"):
        Rover().step(0.0, 0.0, 0.0, 1.0)
