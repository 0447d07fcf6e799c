"""Blind or empty: the view check and the free-space carving, on ray cast frames."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vineyard_nav.core.free_space import seen_through
from vineyard_nav.core.sensor_model import SensorModel, SensorModelConfig
from vineyard_nav.core.transforms import OPTICAL_TO_BODY, camera_to_base_matrix
from vineyard_nav.core.visibility import VisibilityConfig, check_view
from vineyard_nav.sim.frames import realistic_row_frame
from vineyard_nav.sim.scenario import Scenario

D455 = SensorModelConfig()
VLP16 = SensorModelConfig(horizontal_fov_deg=360.0, vertical_fov_deg=30.0, min_range=0.4,
                          max_range=100.0)


def body(matrix: np.ndarray) -> np.ndarray:
    converted = matrix.copy()
    converted[:3, :3] = converted[:3, :3] @ OPTICAL_TO_BODY.T
    return converted


def test_the_ground_patch_follows_the_mount_and_the_field_of_view():
    level_camera = SensorModel(D455, camera_to_base_matrix(0.2, 0, 0.45, 0, 0, 0, False))
    near, far = level_camera.ground_patch(1.5, 0.3)
    assert near == pytest.approx(0.2 + 0.45 / math.tan(math.radians(29.0)), abs=1e-6)
    assert far == pytest.approx(near + 1.5)
    pitched = SensorModel(D455, camera_to_base_matrix(0.2, 0, 0.45, 0, math.radians(10), 0,
                                                     False))
    assert pitched.ground_patch(1.5, 0.3)[0] < near
    lidar = SensorModel(VLP16, camera_to_base_matrix(0.0, 0, 1.5, 0, 0, 0, False))
    assert lidar.ground_patch(1.5, 0.3)[0] == pytest.approx(1.5 / math.tan(math.radians(15)))
    looking_up = SensorModel(D455, camera_to_base_matrix(0.2, 0, 0.45, 0, math.radians(-40),
                                                        0, False))
    assert looking_up.ground_patch(1.5, 0.3) is None


def test_a_row_frame_sees_the_ground_and_a_blanked_one_does_not():
    points, _, matrix = realistic_row_frame()
    sensor = SensorModel(D455, body(matrix))
    base = points @ matrix[:3, :3].T + matrix[:3, 3]
    config = VisibilityConfig()
    assert not check_view(base, sensor, config).blind
    assert check_view(base[:10], sensor, config).blind
    lower_half_covered = base[points[:, 1] < 0.0]
    verdict = check_view(lower_half_covered, sensor, config)
    assert verdict.blind and "no ground" in verdict.reason


def test_a_row_end_is_not_blind():
    """Past the last plant the view is ground and sky: empty for the row fitter, not blind."""
    scenario = Scenario()
    headland = dataclasses.replace(scenario, start=dataclasses.replace(
        scenario.start, along=scenario.row.length))
    headland = dataclasses.replace(headland, row=dataclasses.replace(headland.row, length=4.0),
                                   start=dataclasses.replace(headland.start, along=4.0))
    points, _, matrix = realistic_row_frame(scenario=headland)
    base = points @ matrix[:3, :3].T + matrix[:3, 3]
    assert not check_view(base, SensorModel(D455, body(matrix)), VisibilityConfig()).blind


def test_a_wall_just_ahead_is_an_obstacle_not_blindness():
    """An object 0.6 m ahead fills the view with valid near points: the guard stops for
    it as an obstacle; the view itself is not blind."""
    rows, columns = np.mgrid[-1.0:1.0:200j, 0.0:1.0:120j]
    wall = np.column_stack([np.full(rows.size, 0.8), rows.ravel(), columns.ravel()])
    sensor = SensorModel(D455, camera_to_base_matrix(0.2, 0, 0.45, 0, 0, 0, False))
    assert not check_view(wall, sensor, VisibilityConfig()).blind


def test_an_organised_frame_mostly_invalid_is_blind():
    points, _, matrix = realistic_row_frame()
    base = points @ matrix[:3, :3].T + matrix[:3, 3]
    config = VisibilityConfig(min_patch_points=0)
    assert not check_view(base, None, config, pixels=424 * 240).blind
    assert check_view(base[:2000], None, config, pixels=424 * 240).blind


def test_rays_returning_beyond_a_remembered_point_clear_it():
    """Points in the sensor body frame: the remembered one 0.3 m ahead."""
    remembered = np.array([[0.3, 0.0, 0.0]])
    rng = np.random.default_rng(0)
    angles = rng.uniform(-0.6, 0.6, (20_000, 2))
    directions = np.column_stack([np.ones(len(angles)), np.tan(angles)])
    far_wall = directions * 2.0  # everything returns from 2 m
    assert seen_through(remembered, far_wall).all()
    near_surface = far_wall.copy()
    ahead = np.abs(angles).max(axis=1) < 0.02
    near_surface[ahead] = directions[ahead] * 0.28  # a surface at the point itself
    assert not seen_through(remembered, near_surface).any()
    blocked = far_wall[~ahead]  # no return at all from that direction (too near)
    assert not seen_through(remembered, blocked).any()


def test_an_object_is_cleared_whole_when_most_of_what_the_rays_can_test_is_seen_through():
    from vineyard_nav.core.free_space import clusters, objects_seen_through

    crate = np.array([[0.30, y, z] for y in (-0.05, 0.0, 0.05) for z in (0.1, 0.3)]
                     + [[0.35, y, 0.45] for y in (-0.05, 0.0, 0.05)])
    post = np.array([[1.2, 0.5, 0.2], [1.2, 0.5, 0.3]])
    points = np.concatenate([crate, post])
    labels = clusters(points, 0.08)
    assert len(set(labels[:9])) == 1 and labels[9] == labels[10] != labels[0]
    testable = np.zeros(len(points), bool)
    testable[6:9] = True  # only the crate's top is in a direction the camera has rays in
    through = testable.copy()
    gone = objects_seen_through(points, through, testable)
    assert gone[:9].all() and not gone[9:].any()
    assert not objects_seen_through(points, np.zeros(len(points), bool), testable).any()
