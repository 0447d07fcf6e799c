"""config/<robot>.yaml as the nodes read it: the target approach plans with the robot's body.

A Husky's front corner is 0.6 m from base_link while R is 0.4 m: an approach NMPC with R
alone at base_link (one disk) would drive the corner through points the row NMPC keeps off.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import REPOSITORY
from vineyard_nav.core.approach_config import TargetApproachConfig
from vineyard_nav.core.geometry import Lane, Line, apply_safety_margin
from vineyard_nav.core.nmpc_config import NmpcConfig
from vineyard_nav.core.nmpc_controller import NmpcController
from vineyard_nav.parameters import (
    FOOTPRINT,
    ROBOT,
    build_config,
    dataclass_specs,
    defaults,
    footprint_specs,
    planner_config,
)
from vineyard_nav.tools.replay.settings import load_parameter_file

HUSKY_BODY = (0.99, 0.67)  # length, width [m]


def node_values(robot: str, node: str) -> dict:
    """What a node reads: its ROBOT and footprint defaults, then the robot's file on top."""
    values = defaults((*ROBOT, *footprint_specs()))
    values.update(load_parameter_file(REPOSITORY / "config" / f"{robot}.yaml", node))
    return values


def test_the_approach_declares_the_footprint_as_the_nmpc_controller_does():
    declared = {spec.name: spec for spec in dataclass_specs(NmpcConfig)}
    assert {spec.name: spec for spec in footprint_specs()} == {
        name: declared[name] for name in FOOTPRINT}


@pytest.mark.parametrize("robot", ["jackal", "husky"])
def test_both_nodes_read_the_same_footprint_from_the_robot_file(robot):
    approach = node_values(robot, "target_approach")
    controller = node_values(robot, "nmpc_controller")
    assert {name: approach[name] for name in FOOTPRINT} == {
        name: controller[name] for name in FOOTPRINT}


def test_the_husky_approach_planner_has_the_husky_circles():
    config = planner_config(node_values("husky", "target_approach"))
    assert config.footprint_circles == 3
    assert config.footprint_length == pytest.approx(0.99)
    assert config.safety_margin == pytest.approx(0.4)
    assert config.obstacle_radius == pytest.approx(0.40)
    assert config.circle_offsets == pytest.approx((-0.33, 0.0, 0.33))
    assert (config.limits.linear_max, config.limits.angular_max) == (0.4, 0.5)


@pytest.mark.parametrize("robot", ["jackal", "husky"])
def test_the_robot_files_give_a_valid_target_approach(robot):
    """As the target_approach node builds its config: the robot's limits and R override."""
    values = node_values(robot, "target_approach")
    config = build_config(TargetApproachConfig, values, overrides={
        "maximum_linear_speed": float(values["max_linear_speed"]),
        "maximum_angular_speed": float(values["max_angular_speed"]),
        "safety_margin": float(values["safety_margin"])})
    assert config.stand_off > 0.5 * config.rover_width + config.safety_margin


def body_gap(pose: np.ndarray, point: np.ndarray, body: tuple[float, float]) -> float:
    """Distance from the point to the rover's rectangle at pose (negative: inside it)."""
    x, y, theta = pose
    dx, dy = point[0] - x, point[1] - y
    forward = math.cos(theta) * dx + math.sin(theta) * dy
    left = -math.sin(theta) * dx + math.cos(theta) * dy
    out_x, out_y = abs(forward) - 0.5 * body[0], abs(left) - 0.5 * body[1]
    if out_x <= 0.0 and out_y <= 0.0:
        return max(out_x, out_y)
    return math.hypot(max(out_x, 0.0), max(out_y, 0.0))


def test_a_point_half_a_metre_ahead_of_the_husky_front_corner_constrains_the_plan():
    """The point is 1 m from base_link, far outside R, but in the path of the front corner
    (0.495, 0.335): with the Husky's circles no planned pose puts it inside the body."""
    config = planner_config(node_values("husky", "target_approach"))
    planner = NmpcController(NmpcConfig(**{
        **{name: getattr(config, name) for name in (*FOOTPRINT, "safety_margin", "limits")},
        "max_wall_time": 1.0}))
    borders = Lane(Line(0.0, 1.0), Line(0.0, -1.0))
    point = np.array([1.0, 0.2])
    result = planner.step(apply_safety_margin(borders, config.safety_margin), borders,
                          point[None, :], previous_command=(0.3, 0.0))
    assert result.success
    gaps = [body_gap(pose, point, HUSKY_BODY) for pose in result.trajectory]
    assert min(gaps) > 0.02
