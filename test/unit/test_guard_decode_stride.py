"""The collision guard on the D455's 848x480 read at its derived pixel stride decides as on
every pixel: the same state and the same free distance (to a voxel) for a crate and for a
post a few centimetres wide, in the stop zone at 1.0 m/s, in the slow-down zone and past
both."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_collision_guard import JACKAL, guard_for

from vineyard_nav.core.depth import DepthProjector, Intrinsics
from vineyard_nav.core.pixel_stride import pixel_stride, strided_pixels
from vineyard_nav.sim.scenario import ObstacleSettings, Scenario
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.sim.world import Pose2D

WIDTH, HEIGHT = 848, 480


def _view(size: tuple[float, float, float], ahead: float):
    """The 848x480 depth image (metres) and intrinsics with an object `ahead` of base_link."""
    scenario = Scenario()
    scenario = dataclasses.replace(
        scenario, obstacles=(ObstacleSettings(id="object", along=6.0, lateral=0.0, size=size),),
        camera=dataclasses.replace(scenario.camera, width=WIDTH, height=HEIGHT,
                                   dropout_fraction=0.0))
    sim = Simulation.from_scenario(scenario)
    point = sim.world.centre_line.point_at(6.0 - ahead)
    sim.rover.reset(Pose2D(float(point[0]), float(point[1]), 0.0))
    frame = sim.capture(with_images=True)
    k = frame.intrinsics
    intrinsics = Intrinsics(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                            WIDTH, HEIGHT)
    depth = frame.depth_image.astype(np.float32) * np.float32(0.001)
    return sim, depth, intrinsics, frame.camera_to_base


@pytest.mark.parametrize("size", [(0.4, 0.4, 0.5), (0.06, 0.06, 0.5)], ids=["crate", "post"])
@pytest.mark.parametrize("ahead", [1.0, 1.6, 2.6])
def test_the_strided_decode_sees_what_every_pixel_shows(size, ahead):
    sim, depth, intrinsics, camera_to_base = _view(size, ahead)
    stride = pixel_stride(WIDTH, HEIGHT, JACKAL.max_points)
    assert stride == 3
    decisions = []
    for step in (1, stride):
        points = DepthProjector(intrinsics, stride=step).points(depth)
        guard = guard_for(sim)
        guard.observe(points, camera_to_base, 0.0, None, strided_pixels(WIDTH, HEIGHT, step))
        decisions.append(guard.limit(1.0, 0.0, 0.01))
    every_pixel, strided = decisions
    assert every_pixel.limited is (ahead < 2.0)  # the zones reach 2.0 m beyond the bumper
    assert strided.state is every_pixel.state
    assert strided.ahead == pytest.approx(every_pixel.ahead, abs=JACKAL.voxel_size)
    assert strided.linear <= every_pixel.linear + 0.05
