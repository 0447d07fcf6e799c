"""The lidar as the rover's navigation sensor: scenario settings, mount, beams, people."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vineyard_nav.core.transforms import transform_points
from vineyard_nav.sim.lidar import LidarModel
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.scenario_sections import LidarSettings
from vineyard_nav.sim.simulation import Simulation


def lidar_points_in_world(simulation: Simulation, scan) -> np.ndarray:
    to_world = simulation.rover.base_to_world() @ scan.lidar_to_base
    return transform_points(scan.valid_points(), to_world)


def test_defaults_are_a_camera_rover_with_a_vlp16_on_a_mast():
    scenario = Scenario()
    assert scenario.sensor == "camera"
    assert scenario.lidar == LidarSettings()
    assert (scenario.lidar.rings, scenario.lidar.mount.z, scenario.lidar.rate) == (16, 1.5, 10.0)
    assert LidarModel.from_settings(scenario.lidar) == LidarModel()
    assert Simulation.from_scenario(scenario).lidar is None


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"sensor": "radar"}, r"sensor must be one of"),
        ({"lidar": {"rings": 0}}, r"lidar.rings"),
        ({"lidar": {"min_elevation_deg": 10.0, "max_elevation_deg": -10.0}}, r"elevation"),
        ({"lidar": {"mount": {"z": 5.0}}}, r"lidar.mount.z"),
        ({"lidar": {"mount": {"height": 1.0}}}, r"lidar.mount: unknown key"),
        ({"lidar": {"dropout_fraction": 1.0}}, r"dropout_fraction"),
    ],
)
def test_invalid_lidar_settings_fail_with_the_field_named(data, message):
    with pytest.raises(ValueError, match=message):
        Scenario.from_dict(data)


def test_a_lidar_rover_scans_from_the_scenario_mount():
    simulation = Simulation.from_scenario(Scenario.from_dict({"sensor": "lidar"}))
    lidar = simulation.lidar
    assert lidar is not None
    np.testing.assert_allclose(lidar.lidar_to_base[:3, 3], (0.0, 0.0, 1.5))
    scan = simulation.scan()
    assert scan.x.shape == (16, 1800)
    # The lowest beam meets open ground 1.5 / tan(15 deg) behind the rover; from the mast the
    # top beam clears the 1.8 m canopy along the lane and sees sky.
    behind = -scan.x[0, 850:950]
    assert np.nanmedian(behind) == pytest.approx(1.5 / math.tan(math.radians(15.0)), rel=0.03)
    assert np.isnan(scan.x[15]).mean() > 0.3
    world = lidar_points_in_world(simulation, scan)
    assert np.all(world[:, 2] > -0.2)


def test_rings_elevations_and_mount_angles_come_from_the_scenario():
    scenario = Scenario.from_dict({"sensor": "lidar", "lidar": {
        "rings": 32, "min_elevation_deg": -25.0, "max_elevation_deg": 15.0,
        "azimuth_step_deg": 0.4, "range_noise": 0.0,
        "mount": {"z": 1.0, "yaw_deg": 90.0}}})
    simulation = Simulation.from_scenario(scenario)
    scan = simulation.scan()
    assert scan.x.shape == (32, 900)
    elevation = np.degrees(np.arctan2(scan.z, np.hypot(scan.x, scan.y)))
    np.testing.assert_allclose(np.nanmedian(elevation, axis=1), np.linspace(-25, 15, 32),
                               atol=0.05)
    # Turned 90 degrees left: the lidar's forward column looks across the lane, at a vine
    # row 0.75 m away rather than down the lane.
    mounted = simulation.lidar.lidar_to_base
    np.testing.assert_allclose(mounted[:3, 0], (0.0, 1.0, 0.0), atol=1e-9)
    forward = np.hypot(scan.x[10:20, 0], scan.y[10:20, 0])
    assert np.nanmedian(forward) < 1.5


def test_a_camera_scenario_can_still_ask_for_the_lidar():
    simulation = Simulation.from_scenario(Scenario(), with_lidar=True)
    np.testing.assert_allclose(simulation.lidar.lidar_to_base[:3, 3], (0.0, 0.0, 1.5))


def test_the_lidar_sees_a_person_in_the_lane():
    scenario = Scenario.from_dict({"sensor": "lidar", "lidar": {"mount": {"z": 1.0}},
                                   "people": [{"id": "worker",
                                               "path": [{"along": 4.0, "lateral": 0.0}]}]})
    simulation = Simulation.from_scenario(scenario)
    world = lidar_points_in_world(simulation, simulation.scan())
    near = (np.abs(world[:, 0] - 4.0) < 0.3) & (np.abs(world[:, 1]) < 0.3)
    assert np.count_nonzero(near) > 30
    assert world[near, 2].max() > 1.0
