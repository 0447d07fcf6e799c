"""The collision guard on frames ray cast by the simulator: stop, slow, blind, memory."""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vineyard_nav.core.collision_guard import (
    CollisionGuard,
    CollisionGuardConfig,
    GuardState,
)
from vineyard_nav.core.footprint_sweep import arc_poses, first_contact
from vineyard_nav.core.sensor_model import SensorModel, SensorModelConfig
from vineyard_nav.core.transforms import OPTICAL_TO_BODY
from vineyard_nav.sim.scenario import ObstacleSettings, Scenario
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.sim.world import Pose2D

JACKAL = CollisionGuardConfig()


@lru_cache(maxsize=8)
def simulation(box_along: float | None = None, box_lateral: float = 0.0,
               weeds: int = 0) -> Simulation:
    scenario = Scenario()
    if box_along is not None:
        scenario = dataclasses.replace(scenario, obstacles=(ObstacleSettings(
            id="crate", along=box_along, lateral=box_lateral, size=(0.4, 0.4, 0.5)),))
    if weeds:
        scenario = dataclasses.replace(scenario, grass=dataclasses.replace(
            scenario.grass, weeds=weeds, weed_height=0.4))
    camera = dataclasses.replace(scenario.camera, dropout_fraction=0.0)
    return Simulation.from_scenario(dataclasses.replace(scenario, camera=camera))


def frame_at(sim: Simulation, along: float, lateral: float = 0.0, heading: float = 0.0):
    """(optical points, packed rgb, camera_to_base) of a frame with the rover at a pose."""
    from vineyard_nav.core.cloud_codec import pack_rgb

    point = sim.world.centre_line.point_at(along)
    sim.rover.reset(Pose2D(float(point[0]), float(point[1]) + lateral, heading))
    frame = sim.capture()
    return frame.points, pack_rgb(frame.rgb), sim.camera.camera_to_base


def sensor_of(sim: Simulation) -> SensorModel:
    body = sim.camera.camera_to_base.copy()
    body[:3, :3] = body[:3, :3] @ OPTICAL_TO_BODY.T  # optical -> body axes
    return SensorModel(SensorModelConfig(), body)


def guard_for(sim: Simulation, **changes) -> CollisionGuard:
    return CollisionGuard(dataclasses.replace(JACKAL, **changes), sensor_of(sim))


def test_a_clear_row_passes_the_command_unchanged():
    sim = simulation()
    guard = guard_for(sim)
    points, colours, matrix = frame_at(sim, 2.0)
    view = guard.observe(points, matrix, stamp=0.0, colours=colours)
    assert not view.view.blind
    decision = guard.limit(0.4, 0.1, now=0.05)
    assert decision.state is GuardState.CLEAR
    assert (decision.linear, decision.angular) == (0.4, 0.1)


@pytest.mark.parametrize("ahead, expected", [(2.5, GuardState.CLEAR),
                                             (1.0, GuardState.SLOWING),
                                             (0.82, GuardState.SLOWING)])
def test_a_crate_in_the_lane_slows_the_rover(ahead, expected):
    """The crate's near face is `ahead` - 0.2 m from base_link, the bumper 0.254 m; the
    stop zone at 0.4 m/s (0.23 m) lies inside the camera's minimum range, so a single frame
    can only slow the rover: the stop comes from the memory (next test)."""
    sim = simulation(box_along=6.0)
    guard = guard_for(sim)
    points, colours, matrix = frame_at(sim, 6.0 - ahead)
    guard.observe(points, matrix, stamp=0.0, colours=colours)
    decision = guard.limit(0.4, 0.0, now=0.05)
    assert decision.state is expected, decision
    assert 0.0 <= decision.linear <= 0.4
    if expected is not GuardState.CLEAR:
        gap = ahead - 0.2 - JACKAL.footprint_front
        assert decision.free_distance == pytest.approx(gap, abs=0.06)


def test_a_crate_beside_the_path_does_not_stop_the_rover():
    sim = simulation(box_along=6.0, box_lateral=0.6)  # at the canopy foot, off the path
    guard = guard_for(sim)
    points, colours, matrix = frame_at(sim, 5.0)
    guard.observe(points, matrix, stamp=0.0, colours=colours)
    assert guard.limit(0.4, 0.0, now=0.05).state is GuardState.CLEAR


def approach(guard: CollisionGuard, sim: Simulation, stops: tuple[float, ...]) -> None:
    """Frames with the rover at each `along` in turn, the motion between them given."""
    previous = stops[0]
    for index, along in enumerate(stops):
        points, colours, matrix = frame_at(sim, along)
        guard.observe(points, matrix, stamp=0.1 * index, colours=colours,
                      motion=(along - previous, 0.0, 0.0))
        previous = along


def test_a_crate_lost_inside_the_minimum_range_is_remembered_and_stops_the_rover():
    """Seen 1.0 m ahead, then the rover creeps closer: 0.5 m away the crate's face is 0.3 m
    from the lens, nearer than the D455 measures, and only the memory has it."""
    sim = simulation(box_along=6.0)
    guard = guard_for(sim)
    approach(guard, sim, (5.0, 5.3))
    slowed = guard.limit(0.3, 0.0, now=0.15)
    assert slowed.state is GuardState.SLOWING
    assert slowed.linear <= JACKAL.stopping_speed(slowed.free_distance - JACKAL.stop_margin)
    approach(guard, sim, (5.3, 5.5))
    stopped = guard.limit(0.3, 0.0, now=0.15)
    assert stopped.state is GuardState.STOPPED, stopped
    assert stopped.free_distance < 0.08
    points, colours, matrix = frame_at(sim, 5.5)
    without_memory = guard_for(sim)
    without_memory.observe(points, matrix, stamp=0.1, colours=colours)
    assert without_memory.limit(0.3, 0.0, now=0.15).state is GuardState.BLIND


def test_a_remembered_obstacle_that_has_gone_is_cleared_by_the_rays_through_it():
    guard = guard_for(simulation(box_along=6.0))
    approach(guard, simulation(box_along=6.0), (5.0, 5.3, 5.5))
    assert guard.limit(0.3, 0.0, now=0.25).state is GuardState.STOPPED
    points, colours, matrix = frame_at(simulation(), 5.5)  # the crate taken away
    guard.observe(points, matrix, stamp=0.3, colours=colours, motion=(0.0, 0.0, 0.0))
    assert guard.limit(0.3, 0.0, now=0.35).state is GuardState.CLEAR


def test_an_empty_frame_is_blind_and_stops_the_rover():
    sim = simulation()
    guard = guard_for(sim)
    view = guard.observe(np.zeros((0, 3), np.float32), sim.camera.camera_to_base, stamp=0.0)
    assert view.view.blind
    decision = guard.limit(0.4, 0.0, now=0.01)
    assert decision.state is GuardState.BLIND and decision.linear == 0.0


def test_a_lens_covered_at_the_bottom_is_blind_though_points_remain():
    """Mud over the lower half of the lens: the canopy far ahead is still seen, but no ray
    reaches the ground just ahead, so nothing there is known."""
    sim = simulation()
    guard = guard_for(sim)
    points, colours, matrix = frame_at(sim, 2.0)
    upper = points[:, 1] < 0.0  # optical y points down
    view = guard.observe(points[upper], matrix, stamp=0.0, colours=colours[upper])
    assert view.view.blind, view.view
    assert guard.limit(0.4, 0.0, now=0.01).state is GuardState.BLIND


def test_an_old_view_stops_the_rover():
    sim = simulation()
    guard = guard_for(sim)
    assert guard.limit(0.4, 0.0, now=0.0).state is GuardState.STALE
    points, colours, matrix = frame_at(sim, 2.0)
    guard.observe(points, matrix, stamp=0.0, colours=colours)
    assert guard.limit(0.4, 0.0, now=JACKAL.max_frame_age + 0.01).state is GuardState.STALE


def test_reversing_is_refused_where_a_camera_cannot_see():
    sim = simulation()
    guard = guard_for(sim)
    points, colours, matrix = frame_at(sim, 2.0)
    guard.observe(points, matrix, stamp=0.0, colours=colours)
    decision = guard.limit(-0.2, 0.0, now=0.05)
    assert decision.state is GuardState.STOPPED and decision.linear == 0.0


def test_turning_on_the_spot_into_a_post_is_refused():
    config = CollisionGuardConfig()
    corner_post = np.array([[0.26, 0.30]])  # just outside the front left corner
    guard = CollisionGuard(config)
    guard.view = _view(corner_post)
    assert guard.limit(0.0, 0.5, now=0.0).state is GuardState.STOPPED  # sweeps into it
    far_post = np.array([[1.5, 0.3]])
    guard.view = _view(far_post)
    assert guard.limit(0.0, 0.5, now=0.0).state is GuardState.CLEAR


def test_weeds_in_the_lane_are_obstacles_unless_traversable_vegetation_is_on():
    sim = simulation(weeds=400)
    points, colours, matrix = frame_at(sim, 3.0)
    strict = guard_for(sim)
    strict.observe(points, matrix, stamp=0.0, colours=colours)
    lenient = guard_for(sim, traversable_vegetation=True)
    lenient.observe(points, matrix, stamp=0.0, colours=colours)

    def in_lane(view) -> int:
        return int(np.count_nonzero(np.abs(view.obstacles[:, 1]) < 0.4))

    assert in_lane(strict.view) > 20
    assert in_lane(lenient.view) < 0.1 * in_lane(strict.view)


def _view(points_xy: np.ndarray):
    from vineyard_nav.core.collision_guard import GuardView
    from vineyard_nav.core.visibility import ViewCheck

    points = np.column_stack([points_xy, np.full(len(points_xy), 0.3)])
    return GuardView(0.0, points, ViewCheck.clear())


@settings(max_examples=200, deadline=None)
@given(linear=st.floats(-1.0, 2.0), angular=st.floats(-4.0, 4.0),
       xs=st.lists(st.floats(-1.5, 4.0), max_size=30),
       ys=st.lists(st.floats(-2.0, 2.0), max_size=30))
def test_the_guard_never_adds_speed_and_never_answers_nan(linear, angular, xs, ys):
    count = min(len(xs), len(ys))
    guard = CollisionGuard(JACKAL, SensorModel(SensorModelConfig(horizontal_fov_deg=360.0),
                                                np.eye(4)))
    guard.view = _view(np.column_stack([xs[:count], ys[:count]]).reshape(-1, 2))
    decision = guard.limit(linear, angular, now=0.0)
    assert math.isfinite(decision.linear) and math.isfinite(decision.angular)
    assert abs(decision.linear) <= abs(linear) + 1e-12
    assert abs(decision.angular) <= abs(angular) + 1e-12
    assert decision.linear * linear >= 0.0 and decision.angular * angular >= 0.0
    nan = guard.limit(float("nan"), 0.1, now=0.0)
    assert (nan.linear, nan.angular) == (0.0, 0.0)


def test_the_first_contact_follows_the_arc():
    config = CollisionGuardConfig()
    poses = arc_poses(0.4, 0.4, 2.0, 0.05)  # radius 1 m to the left
    end = poses[-1]
    assert math.hypot(end[0], end[1] - 1.0) == pytest.approx(1.0, abs=1e-9)
    straight_ahead = np.array([[1.0, 0.0]])
    assert first_contact(straight_ahead, 0.4, 0.0, 2.0, config) == pytest.approx(
        1.0 - config.footprint_front, abs=0.03)
    # Turning hard left, the point straight ahead is swept past by the right side only
    # much later (or not at all within 0.5 m).
    assert first_contact(straight_ahead, 0.4, 1.6, 0.5, config) == math.inf


def test_the_forwarder_clamps_guards_counts_and_reports_blocked():
    from vineyard_nav.core.nmpc_config import VelocityLimits
    from vineyard_nav.supervision.forwarding import CommandForwarder

    limits = VelocityLimits(0.0, 0.4, 0.5)
    assert limits.clip(3.0, -9.0) == (0.4, -0.5)
    assert limits.clip(-1.0, 0.2) == (0.0, 0.2)
    assert limits.clip(float("nan"), 0.2) == (0.0, 0.0)
    assert limits.clip(0.2, float("inf")) == (0.0, 0.0)
    guard = CollisionGuard(JACKAL)
    forwarder = CommandForwarder(limits, guard, blocked_after=1.0)
    guard.view = _view(np.zeros((0, 2)))
    sent = forwarder.forward(0.9, 0.1, now=0.0)
    assert (sent.linear, sent.angular) == (0.4, 0.1) and not sent.blocked
    forwarder.forward(0.4, 0.0, now=0.1)
    assert forwarder.travelled == pytest.approx(0.04, abs=1e-9)
    crate = np.array([[0.30, 0.0], [0.30, 0.1]])  # 5 cm in front of the bumper
    for step in range(12):
        guard.view = _view(crate)
        guard.view = dataclasses.replace(guard.view, stamp=0.2 + 0.1 * step)
        sent = forwarder.forward(0.4, 0.0, now=0.2 + 0.1 * step)
        assert sent.linear == 0.0
    assert sent.blocked and sent.guard.state is GuardState.STOPPED
    # The crate has gone: the rover waits resume_delay (core.obstacle_hold), then drives.
    for now in (1.5, 2.0, 2.6):
        guard.view = dataclasses.replace(_view(np.zeros((0, 2))), stamp=now)
        sent = forwarder.forward(0.4, 0.0, now=now)
    assert sent.linear == 0.4 and not sent.blocked


def test_the_row_detectors_memory_forgets_an_obstacle_the_rays_now_see_past():
    """A crate seen, then lost inside the minimum range (remembered: the NMPC keeps R from
    it), then gone: the frame's rays reach the ground beyond where it was, so the memory
    lets it go and the lane is driven on again."""
    from vineyard_nav.core.obstacle_memory import ObstacleMemory
    from vineyard_nav.core.row_fitting import RowFitter, RowFitterConfig

    sim = simulation(box_along=6.0)
    fitter = RowFitter(RowFitterConfig())
    memory = ObstacleMemory(sim.camera.camera_to_base)

    def step(world: Simulation, along: float, motion):
        points, colours, matrix = frame_at(world, along)
        result = fitter.fit_camera(points, matrix, colours)
        return memory.remembered(result, motion, points)

    step(sim, 5.0, (0.0, 0.0, 0.0))
    near = step(sim, 5.5, (0.5, 0.0, 0.0))
    ahead = near.obstacle_points
    in_path = ahead[(ahead[:, 0] < 0.8) & (np.abs(ahead[:, 1]) < 0.3)]
    assert len(in_path) > 0  # the crate, remembered
    cleared = step(simulation(), 5.5, (0.0, 0.0, 0.0))
    ahead = cleared.obstacle_points
    assert not np.any((ahead[:, 0] < 0.8) & (np.abs(ahead[:, 1]) < 0.3))


def _first_limit_before_a_walking_worker(moving: bool, age: float = 0.2,
                                         speed: float = 1.0) -> tuple[float, float]:
    """Drive person_steps_out open loop at `speed` and ask the guard, with views `age`
    seconds old as over DDS here, whether `speed` may go on. Returns the gap [m] from the
    bumper (where it will be when the command acts) to the worker's near side, and the
    worker's distance from the centre line, at the first limited command."""
    from vineyard_nav.core.cloud_codec import pack_rgb
    from vineyard_nav.core.moving_obstacles import MovingObstacleConfig
    from vineyard_nav.paths import scenario_file

    scenario = Scenario.from_yaml(scenario_file("person_steps_out"))
    scenario = dataclasses.replace(scenario, start=dataclasses.replace(scenario.start,
                                                                       along=6.5))
    sim = Simulation.from_scenario(scenario)
    guard = CollisionGuard(dataclasses.replace(JACKAL, traversable_vegetation=True),
                           sensor_of(sim), moving=MovingObstacleConfig(enabled=moving))
    worker = sim.world.people.person("worker")
    now, step, next_frame, last = 0.0, 0.02, 0.0, None
    while now < 4.0:
        now += step
        state = sim.step(speed, 0.0, step, now)
        if now + 1e-9 < next_frame:
            continue
        next_frame += 1.0 / 15.0
        frame = sim.capture()
        motion = None if last is None else (state.x - last, 0.0, 0.0)  # a straight row
        last = state.x
        guard.observe(frame.points, sim.camera.camera_to_base, now, pack_rgb(frame.rgb),
                      motion=motion)
        decision = guard.limit(speed, 0.0, now + age, motion=(state.v * age, 0.0, 0.0))
        if decision.linear < speed - 1e-6:
            bumper = state.x + state.v * age + JACKAL.footprint_front
            return worker.x - 0.15 - bumper, abs(worker.y)
    raise AssertionError("the guard never limited the command")


def test_a_worker_walking_into_the_lane_is_braked_for_before_they_reach_it():
    """person_steps_out at 1.0 m/s: the worker walks in from the next lane at 0.93 m/s and
    stands 0.35 m beyond the bumper. Braking from 1.0 m/s after the 0.2 s reaction takes
    0.83 m at the guard's 0.8 m/s^2. The guard that checks the worker where the view saw
    them slows only once they are in the path, with too little room left; following their
    walk, it slows while they are still beside the lane."""
    static_gap, static_lateral = _first_limit_before_a_walking_worker(moving=False)
    gap, lateral = _first_limit_before_a_walking_worker(moving=True)
    assert static_gap < JACKAL.stopping_distance(1.0)  # too late: the reason for the sweep
    assert gap > JACKAL.stopping_distance(1.0) + 0.2, (gap, lateral)
    assert lateral > 0.9 > static_lateral
