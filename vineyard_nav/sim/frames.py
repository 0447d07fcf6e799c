"""Ready-made realistic camera frames for benchmarks and perception tests.

Perception code needs frames that look like the field (ground, vine walls with gaps, the next
rows behind them) without running a simulation loop; this builds the default straight row,
puts the rover at its start and captures one frame.
"""

from __future__ import annotations

import dataclasses
from functools import lru_cache

import numpy as np

from vineyard_nav.sim.camera import DepthCamera, DepthCameraModel
from vineyard_nav.sim.rover import Rover, rover_spec
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.simulation import mount_from_settings
from vineyard_nav.sim.world import VineyardWorld


@lru_cache(maxsize=4)
def _camera(scenario: Scenario, width: int, height: int) -> DepthCamera:
    world = VineyardWorld.build(scenario)
    settings = dataclasses.replace(scenario.camera, width=width, height=height)
    mount = mount_from_settings(settings.mount, rover_spec(scenario.rover).camera_mount)
    return DepthCamera(world, DepthCameraModel.from_settings(settings), mount)


def realistic_row_frame(
    width: int = 424, height: int = 240, seed: int = 0, scenario: Scenario | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points_optical float32 (N, 3), rgb uint8 (N, 3), camera_to_base 4x4).

    The seed picks both the vineyard layout (it replaces the scenario's seed) and the sensor
    noise, so one seed is one reproducible frame. Worlds are cached, so repeated calls with
    the same seed and resolution cost one ray cast.
    """
    scenario = dataclasses.replace(scenario or Scenario(), seed=seed)
    camera = _camera(scenario, width, height)
    rover = Rover.in_world(camera.world)
    frame = camera.capture(rover.base_to_world(), np.random.default_rng(seed))
    return frame.points, frame.rgb, frame.camera_to_base.copy()
