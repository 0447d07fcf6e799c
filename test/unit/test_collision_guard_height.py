"""The collision guard's height band reaches the rover's highest point, its sensor.

A Husky's D455 at 0.60 m has its top at 0.615 m, above the body's 0.6 m: a branch at
0.65 m strikes the camera, so it must count. A Jackal's camera at 0.45 m stays below the
body's band, so the same branch passes over the rover and is canopy overhead.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vineyard_nav.core.collision_guard import (
    CollisionGuard,
    CollisionGuardConfig,
    GuardState,
)
from vineyard_nav.core.sensor_model import SensorModel, SensorModelConfig

HUSKY = CollisionGuardConfig(rover_length=0.99, rover_width=0.67)
JACKAL = CollisionGuardConfig()
CAMERA = SensorModelConfig()
LIDAR = SensorModelConfig(horizontal_fov_deg=360.0, vertical_fov_deg=30.0, min_range=0.3,
                          max_range=100.0, top_above_origin=0.035)


def mount(x: float, z: float, pitch_deg: float = 0.0) -> np.ndarray:
    """The sensor's body frame in base_link: at (x, 0, z), pitched down by pitch_deg."""
    pitch = math.radians(pitch_deg)
    matrix = np.eye(4)
    matrix[:3, :3] = [[math.cos(pitch), 0.0, math.sin(pitch)], [0.0, 1.0, 0.0],
                      [-math.sin(pitch), 0.0, math.cos(pitch)]]
    matrix[:3, 3] = (x, 0.0, z)
    return matrix


def frame(sensor_to_base: np.ndarray, front: float, low: float, high: float) -> np.ndarray:
    """Flat ground ahead and a branch across the lane from `front` to front + 0.05 m ahead
    between heights low and high [m], as points (N, 3) in the sensor frame."""
    xs, ys = np.meshgrid(np.arange(0.3, 4.0, 0.02), np.arange(-1.5, 1.5, 0.02))
    ground = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    bx, by, bz = np.meshgrid(np.arange(front, front + 0.05, 0.01), np.arange(-0.3, 0.3, 0.01),
                             np.arange(low, high, 0.01))
    branch = np.column_stack([bx.ravel(), by.ravel(), bz.ravel()])
    points = np.concatenate([ground, branch])
    base_to_sensor = np.linalg.inv(sensor_to_base)
    return points @ base_to_sensor[:3, :3].T + base_to_sensor[:3, 3]


def decide(config: CollisionGuardConfig, sensor: SensorModel, front: float, low: float,
           high: float, speed: float = 0.4):
    guard = CollisionGuard(config, sensor)
    view = guard.observe(frame(sensor.sensor_to_base, front, low, high),
                         sensor.sensor_to_base, stamp=0.0)
    assert not view.view.blind, view.view.reason
    return guard.limit(speed, 0.0, now=0.05)


def test_a_branch_at_the_husky_cameras_height_stops_the_rover():
    """Old band (0.12-0.6 m): the branch at 0.63-0.67 m was ignored and the camera hit it."""
    sensor = SensorModel(CAMERA, mount(0.35, 0.60, 6.0))
    decision = decide(HUSKY, sensor, HUSKY.footprint_front + 0.03, 0.63, 0.67)
    assert decision.state is GuardState.STOPPED
    assert decision.linear == 0.0


def test_the_same_branch_slows_the_husky_from_further_away_at_speed():
    sensor = SensorModel(CAMERA, mount(0.35, 0.60, 6.0))
    decision = decide(HUSKY, sensor, HUSKY.footprint_front + 0.4, 0.63, 0.67, speed=1.0)
    assert decision.state is not GuardState.CLEAR
    assert decision.linear < 1.0


def test_a_branch_above_the_jackal_is_canopy_overhead():
    sensor = SensorModel(CAMERA, mount(0.25, 0.45, 6.0))
    decision = decide(JACKAL, sensor, JACKAL.footprint_front + 0.03, 0.63, 0.67)
    assert decision.state is GuardState.CLEAR
    assert (decision.linear, decision.angular) == (0.4, 0.0)


def test_the_body_band_still_counts_below_a_low_camera():
    sensor = SensorModel(CAMERA, mount(0.25, 0.45, 6.0))
    decision = decide(JACKAL, sensor, JACKAL.footprint_front + 0.03, 0.52, 0.58)
    assert decision.state is GuardState.STOPPED


def test_a_wire_below_a_lidar_on_a_mast_counts_and_one_above_it_does_not():
    sensor = SensorModel(LIDAR, mount(0.0, 1.5))
    below = decide(HUSKY, sensor, HUSKY.footprint_front + 0.03, 1.40, 1.45)
    assert below.state is GuardState.STOPPED
    above = decide(HUSKY, sensor, HUSKY.footprint_front + 0.03, 1.70, 1.75)
    assert above.state is GuardState.CLEAR


@pytest.mark.parametrize("z, expected", [(0.45, 0.6), (0.60, 0.715), (1.5, 1.635)])
def test_the_band_top_is_the_body_or_the_sensor_top_plus_the_margin(z, expected):
    size = LIDAR.top_above_origin if z > 1.0 else CAMERA.top_above_origin
    assert HUSKY.band_top(z + size) == pytest.approx(expected)
    assert HUSKY.band_top(None) == HUSKY.max_height
    assert HUSKY.band_top(math.nan) == HUSKY.max_height


def test_the_start_up_line_names_the_band_and_where_its_top_comes_from():
    husky = CollisionGuard(HUSKY, SensorModel(CAMERA, mount(0.35, 0.60, 6.0)))
    assert husky.height_band == pytest.approx((0.12, 0.715))
    assert husky.describe_height_band() == (
        "collision guard: counting points 0.12-0.71 m above the ground "
        "(sensor top 0.61 m + 0.10 m margin)")
    jackal = CollisionGuard(JACKAL, SensorModel(CAMERA, mount(0.25, 0.45, 6.0)))
    assert jackal.height_band == pytest.approx((0.12, 0.6))
    assert "the body's max_height" in jackal.describe_height_band()
