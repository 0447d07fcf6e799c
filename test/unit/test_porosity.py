"""Porosity: dry weeds the rays see through are driven through, thin solid objects are not."""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np
import pytest

from vineyard_nav.core.cloud_codec import pack_rgb
from vineyard_nav.core.collision_guard import CollisionGuard, CollisionGuardConfig
from vineyard_nav.core.porosity import PorousColumns, column_clusters, silhouette_porosity
from vineyard_nav.core.row_fitting import RowFitter, RowFitterConfig
from vineyard_nav.core.sensor_model import SensorModel, SensorModelConfig
from vineyard_nav.core.transforms import OPTICAL_TO_BODY
from vineyard_nav.sim.scenario import ObstacleSettings, Scenario
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.sim.world import Pose2D

pytestmark = pytest.mark.unit
POROSITY_OFF = 1.01


@lru_cache(maxsize=4)
def simulation(obstacle: ObstacleSettings | None = None, weeds: int = 0) -> Simulation:
    scenario = Scenario()
    if obstacle is not None:
        scenario = dataclasses.replace(scenario, obstacles=(obstacle,))
    if weeds:  # dry (yellow-brown) weeds: the colour test does not recognise them
        scenario = dataclasses.replace(scenario, grass=dataclasses.replace(
            scenario.grass, weeds=weeds, weed_height=0.45, weed_colour="dry"))
    camera = dataclasses.replace(scenario.camera, dropout_fraction=0.0)
    return Simulation.from_scenario(dataclasses.replace(scenario, camera=camera))


def frame_at(sim: Simulation, along: float):
    point = sim.world.centre_line.point_at(along)
    sim.rover.reset(Pose2D(float(point[0]), float(point[1]), 0.0))
    frame = sim.capture()
    return frame.points, pack_rgb(frame.rgb), sim.camera.camera_to_base


def guard_for(sim: Simulation, **changes) -> CollisionGuard:
    body = sim.camera.camera_to_base.copy()
    body[:3, :3] = body[:3, :3] @ OPTICAL_TO_BODY.T
    config = dataclasses.replace(CollisionGuardConfig(traversable_vegetation=True), **changes)
    return CollisionGuard(config, SensorModel(SensorModelConfig(), body))


def in_lane(points: np.ndarray) -> int:
    return int(np.count_nonzero((np.abs(points[:, 1]) < 0.4) & (points[:, 0] < 3.0)))


def test_a_patch_of_dry_weeds_is_seen_through_and_driven_through():
    sim = simulation(weeds=400)
    strict, porous = guard_for(sim, vegetation_porosity=POROSITY_OFF), guard_for(sim)
    kept_strict = kept_porous = 0
    for along in (2.0, 3.0, 4.0, 5.0):
        points, colours, matrix = frame_at(sim, along)
        strict.observe(points, matrix, stamp=0.0, colours=colours)
        porous.observe(points, matrix, stamp=0.0, colours=colours)
        kept_strict += in_lane(strict.view.obstacles)
        kept_porous += in_lane(porous.view.obstacles)
    assert kept_strict > 40  # dry weeds are obstacles by colour and height alone
    assert kept_porous < 0.35 * kept_strict


def test_the_row_fitter_drops_dry_weeds_from_the_obstacles_the_nmpc_keeps_clear_of():
    sim = simulation(weeds=400)
    config = RowFitterConfig(traversable_vegetation=True)
    strict = RowFitter(dataclasses.replace(config, vegetation_porosity=POROSITY_OFF))
    porous = RowFitter(config)
    kept_strict = kept_porous = 0
    for along in (2.0, 3.0, 4.0, 5.0):
        points, colours, matrix = frame_at(sim, along)
        kept_strict += len(strict.fit_camera(points, matrix, colours).obstacle_points)
        kept_porous += len(porous.fit_camera(points, matrix, colours).obstacle_points)
    assert kept_strict > 20
    assert kept_porous < 0.5 * kept_strict


@pytest.mark.parametrize("obstacle", [
    ObstacleSettings(id="stake", kind="post", along=3.0, size=(0.03, 0.03, 0.4),
                     colour="#9a7b4f"),
    ObstacleSettings(id="crate", kind="box", along=3.0, size=(0.4, 0.4, 0.45),
                     colour="#9a7b4f"),
    ObstacleSettings(id="brick", kind="box", along=3.0, size=(0.15, 0.15, 0.3),
                     colour="#a06040"),
])
def test_a_thin_or_low_solid_object_is_not_seen_through_and_slows_or_stops_the_rover(obstacle):
    sim = simulation(obstacle)
    guard, strict = guard_for(sim), guard_for(sim, vegetation_porosity=POROSITY_OFF)
    previous = None
    for along in (1.2, 1.8, 2.3):  # approaching it, the porous memory in play
        points, colours, matrix = frame_at(sim, along)
        motion = None if previous is None else (along - previous, 0.0, 0.0)
        for each in (guard, strict):
            each.observe(points, matrix, stamp=along, colours=colours, motion=motion)
        previous = along
    decision = guard.limit(0.4, 0.0, now=2.3)
    assert decision.limited and decision.free_distance < 0.5, decision
    assert decision == strict.limit(0.4, 0.0, now=2.3)  # as if porosity were off


def test_a_silhouette_is_porous_when_returns_come_from_behind_it():
    # A cluster of returns 2 m ahead on five rows; between its returns, the frame's other
    # returns in the same directions either stop at it (solid) or come from 5 m (porous).
    azimuth = np.radians(np.linspace(-2.0, 2.0, 21))
    elevation = np.radians(np.arange(5) * 0.5 + 0.1)
    grid_azimuth, grid_elevation = (g.ravel() for g in np.meshgrid(azimuth, elevation))
    directions = np.stack([np.cos(grid_elevation) * np.cos(grid_azimuth),
                           np.cos(grid_elevation) * np.sin(grid_azimuth),
                           np.sin(grid_elevation)])
    member = (np.arange(directions.shape[1]) % 2 == 0)
    for behind, porous in ((2.0, False), (5.0, True)):
        frame = directions * np.where(member, 2.0, behind)
        share, tiny = silhouette_porosity(frame, np.zeros(3), np.where(member, 0, -1), 1, 0.1)
        assert not tiny[0]
        assert (share[0] > 0.3) == porous, share


def test_column_clusters_joins_touching_columns_only():
    labels, count = column_clusters(np.array([0, 1, 2, 5, 6, 0]), np.array([0, 1, 1, 5, 5, -3]))
    assert count == 3
    assert labels[0] == labels[1] == labels[2]
    assert labels[3] == labels[4] != labels[0]
    assert labels[5] not in (labels[0], labels[3])


def test_porous_columns_move_with_the_rover_and_expire_with_travel():
    memory = PorousColumns(reach=0.05, travel_limit=1.0)
    memory.add(np.array([[1.0, 0.2]]))
    memory.move((0.5, 0.0, 0.0))
    assert memory.covers(np.array([[0.5, 0.2], [1.0, 0.2]])).tolist() == [True, False]
    memory.move((0.6, 0.0, 0.0))
    assert not memory.covers(np.array([[-0.1, 0.2]])).any()
    memory.add(np.array([[1.0, 0.2]]))
    memory.move(None)
    assert not memory.covers(np.array([[1.0, 0.2]])).any()
