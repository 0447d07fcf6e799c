"""The naive baseline on frames ray cast by the simulator, and on hand-made medians."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from vineyard_nav.core.baseline import BaselineConfig, BaselineController, side_medians
from vineyard_nav.paths import scenario_file
from vineyard_nav.sim.scenario import MountSettings, Scenario
from vineyard_nav.sim.simulation import Simulation


def straight(offset: float = 0.0, heading_deg: float = 0.0, pitch_deg: float | None = None
             ) -> Scenario:
    scenario = Scenario.from_yaml(scenario_file("straight_1p5"))
    scenario = replace(scenario, row=replace(scenario.row, length=8.0),
                       start=replace(scenario.start, offset=offset, heading_deg=heading_deg))
    if pitch_deg is not None:
        mount = replace(scenario.camera.mount or MountSettings(), pitch_deg=pitch_deg)
        scenario = replace(scenario, camera=replace(scenario.camera, mount=mount))
    return scenario


def first_command(scenario: Scenario, config: BaselineConfig | None = None):
    simulation = Simulation.from_scenario(scenario)
    frame = simulation.capture()
    state = simulation.rover.state
    truth = float(simulation.world.lateral_offset(state.x, state.y))
    return BaselineController(config).step(frame.points, frame.camera_to_base, 0.0), truth


def test_a_centred_rover_sees_both_rows_and_drives_straight_on():
    command, truth = first_command(straight())
    assert command.state == "both_sides"
    assert command.left > 0.3 and command.right < -0.3
    assert abs(command.offset - truth) < 0.05
    assert command.linear == pytest.approx(0.4)
    assert abs(command.angular) < 0.06


@pytest.mark.parametrize("offset", [0.2, -0.2])
def test_an_offset_rover_measures_its_offset_and_steers_back(offset):
    command, truth = first_command(straight(offset=offset))
    assert truth == pytest.approx(offset, abs=0.01)
    assert command.offset == pytest.approx(truth, abs=0.06)
    assert np.sign(command.angular) == -np.sign(offset)  # omega = -k * offset


def test_ground_levelling_keeps_a_pitched_camera_from_taking_ground_for_plants():
    level, _ = first_command(straight(pitch_deg=12.0))
    assert level.state == "both_sides"
    assert abs(level.offset) < 0.08


def test_the_clamp_bounds_the_turn():
    command, _ = first_command(straight(offset=0.3), BaselineConfig(gain=10.0))
    assert abs(command.angular) == pytest.approx(0.5)


def test_the_band_keeps_only_plant_heights_and_the_look_ahead_window():
    config = BaselineConfig(min_side_points=1)
    points = np.array([[1.0, 0.7, 1.0],    # left plant
                       [2.0, -0.8, 0.5],   # right plant
                       [1.0, 0.2, 0.05],   # grass: too low
                       [1.0, -0.1, 2.5],   # too high
                       [0.3, 0.4, 1.0],    # too close
                       [5.0, -0.3, 1.0]])  # too far
    assert side_medians(points, config) == (pytest.approx(0.7), pytest.approx(-0.8))


def test_one_side_missing_keeps_half_the_last_width_from_the_other():
    controller = BaselineController()
    controller.decide(0.75, -0.75, 0.0)
    command = controller.decide(0.55, None, 0.1)  # the left row is 0.2 m closer
    assert command.state == "left_only"
    assert command.offset == pytest.approx(0.2)
    assert command.angular < 0.0


def test_one_side_missing_before_any_width_holds_the_last_offset():
    command = BaselineController().decide(None, -0.6, 0.0)
    assert command.state == "right_only"
    assert command.offset == pytest.approx(0.0)
    assert command.linear > 0.0


def test_nothing_seen_stops_and_a_row_end_is_coasted_out_of_then_stopped():
    assert BaselineController().decide(None, None, 0.0).command == (0.0, 0.0)
    controller = BaselineController(BaselineConfig(row_end_coast=1.0, linear_speed=0.4))
    controller.decide(0.7, -0.7, 0.0)
    coasting = controller.decide(None, None, 1.0)
    assert coasting.state == "coasting" and coasting.command == (0.4, 0.0)
    assert controller.decide(None, None, 2.0).state == "coasting"  # 0.4 m of 1 m
    assert controller.decide(None, None, 3.6).command == (0.0, 0.0)  # 1.04 m


def test_every_setting_is_described_and_ranges_are_enforced():
    assert all("description" in item.metadata for item in fields(BaselineConfig))
    with pytest.raises(ValueError):
        BaselineController(BaselineConfig(gain=-1.0))
    with pytest.raises(ValueError):
        BaselineController(BaselineConfig(height_min=1.0, height_max=0.5))
