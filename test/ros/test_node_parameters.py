"""Parameters a user can trust: every shipped config starts every node, a bad value or a
typo'd name stops the node with the name and the reason, and descriptors carry the ranges
`ros2 param describe` shows."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter

from conftest import REPOSITORY
from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.nodes.fallback_controller import FallbackControllerNode
from vineyard_nav.nodes.nmpc_controller import NmpcControllerNode
from vineyard_nav.nodes.row_detector import RowDetector
from vineyard_nav.nodes.supervisor import SupervisorNode
from vineyard_nav.nodes.target_approach import TargetApproachNode
from vineyard_nav.nodes.target_detector import TargetDetectorNode
from vineyard_nav.ros.parameters import ParameterError, unknown_parameter_reasons

NODES = (RowDetector, NmpcControllerNode, FallbackControllerNode, TargetDetectorNode,
         TargetApproachNode, SupervisorNode)
CONFIGS = sorted((REPOSITORY / "config").glob("*.yaml"))


@pytest.fixture
def context_with(ros_domain) -> Iterator:
    """rclpy contexts started with the given ROS arguments, shut down after the test."""
    contexts: list[Context] = []

    def start(*ros_arguments: str) -> Context:
        context = Context()
        rclpy.init(args=["node", "--ros-args", *ros_arguments], context=context,
                   domain_id=ros_domain)
        contexts.append(context)
        return context

    yield start
    for context in contexts:
        rclpy.try_shutdown(context=context)


def test_the_shipped_configs_are_all_found():
    assert {"jackal.yaml", "husky.yaml", "sim.yaml"} <= {path.name for path in CONFIGS}


@pytest.mark.parametrize("config", CONFIGS, ids=[path.stem for path in CONFIGS])
def test_every_node_starts_with_every_shipped_config(config: Path, context_with):
    context = context_with("--params-file", str(config))
    for node_type in NODES:
        node = node_type(context=context)  # raises ParameterError on any bad parameter
        try:
            assert node.parameters.values
        finally:
            node.destroy_node()


@pytest.mark.parametrize("robot", ["jackal", "husky"])
def test_every_node_starts_with_jackal_fast_over_a_robot_config(robot: str, context_with):
    """The 1.0 m/s settings layered as a user layers them (later files win)."""
    context = context_with("--params-file", str(REPOSITORY / "config" / f"{robot}.yaml"),
                           "--params-file", str(REPOSITORY / "config" / "jackal_fast.yaml"))
    for node_type in NODES:
        node = node_type(context=context)
        try:
            values = node.parameters.values
            if "max_linear_speed" in values:
                assert values["max_linear_speed"] == 1.0
        finally:
            node.destroy_node()


def test_an_out_of_range_value_stops_the_node_naming_it(ros_context):
    with pytest.raises(ParameterError, match=r"max_linear_speed must be <= 2.0, got 9.0"):
        SupervisorNode(context=ros_context,
                       parameter_overrides=[Parameter("max_linear_speed", value=9.0)])


def test_a_value_of_the_wrong_type_stops_the_node_naming_it(ros_context):
    with pytest.raises(ParameterError, match=r"publish_rate must be a float, got str"):
        SupervisorNode(context=ros_context,
                       parameter_overrides=[Parameter("publish_rate", value="fast")])


def test_a_value_failing_the_cross_field_check_stops_the_node(ros_context):
    overrides = [Parameter(name, value=value) for name, value in (
        ("stand_off", 0.5), ("rover_width", 0.67), ("safety_margin", 0.4))]
    with pytest.raises(ParameterError, match="stand_off must exceed half the rover_width"):
        TargetApproachNode(context=ros_context, parameter_overrides=overrides)


def test_a_typo_in_a_name_stops_the_node_with_a_suggestion(context_with):
    context = context_with("-p", "max_linear_sped:=0.3")
    with pytest.raises(ParameterError, match=(
            r"max_linear_sped is not a parameter of any vineyard_nav node; "
            r"did you mean 'max_linear_speed'\?")):
        SupervisorNode(context=context)


def test_a_name_of_another_of_our_nodes_or_of_ros_is_not_unknown():
    known = {"voxel_size", "mission"}
    assert unknown_parameter_reasons(
        ["voxel_size", "use_sim_time", "qos_overrides./cmd_vel.publisher.depth",
         "start_type_description_service"], known) == []
    assert unknown_parameter_reasons(["nothing_like_it"], known) == [
        "nothing_like_it is not a parameter of any vineyard_nav node"]


def test_a_shared_key_of_another_node_reaches_this_one_harmlessly(context_with):
    # voxel_size belongs to the row detector; a `/**:` section gives it to the supervisor too.
    context = context_with("-p", "voxel_size:=0.05")
    SupervisorNode(context=context).destroy_node()


def test_descriptors_carry_the_ranges(ros_context):
    node = SupervisorNode(context=ros_context)
    try:
        speed, rate, lane = node.describe_parameters(
            ["max_linear_speed", "publish_rate", "lane_mode"])
        assert (speed.floating_point_range[0].from_value,
                speed.floating_point_range[0].to_value) == (0.0, 2.0)
        assert (rate.floating_point_range[0].from_value,
                rate.floating_point_range[0].to_value) == (10.0, 100.0)
        assert "One of: centre, left, right." in lane.description
    finally:
        node.destroy_node()
    detector = RowDetector(context=ros_context)
    try:
        (depth,) = detector.describe_parameters(["qos_depth"])
        assert (depth.integer_range[0].from_value, depth.integer_range[0].to_value) == (1, 100)
    finally:
        detector.destroy_node()


def test_a_bad_runtime_change_is_refused_and_the_value_kept(ros_context):
    node = SupervisorNode(context=ros_context)
    try:
        (result,) = node.set_parameters([Parameter("max_linear_speed", value=5.0)])
        assert not result.successful and "max_linear_speed" in result.reason
        assert node.parameters.values["max_linear_speed"] == 0.4
    finally:
        node.destroy_node()


def test_the_node_process_logs_the_error_and_exits_with_code_2(ros_domain):
    process = subprocess.run(
        [sys.executable, "-m", "vineyard_nav.nodes.fallback_controller", "--ros-args",
         "-p", "max_angular_speed:=-1.0"],
        capture_output=True, text=True, timeout=60)
    assert process.returncode == 2, process.stderr
    assert "ERROR" in process.stderr and "max_angular_speed must be >= 0.0" in process.stderr


def test_the_supervisor_judges_a_fit_s_heading_by_the_configured_lane_tracker_limits(
        context_with):
    """The supervisor trusts a short fit's heading by the NMPC's lane tracker rule, with the
    lane_tracking_* values it is given, not the tracker's defaults."""
    def trusted_after_a_short_turned_fit(*ros_arguments: str) -> float | None:
        node = SupervisorNode(context=context_with(*ros_arguments))
        try:
            state = node.state
            state.note_row_status(RowStatus.OK, 0.0)
            state.note_row_heading(0.0, 5.0)  # a long fit: trusted, the row straight ahead
            # 16 deg on 1.6 m of row: within 8 deg plus the row's bend, beyond 0.5 deg plus it.
            state.note_row_heading(math.radians(16.0), 1.6)
            return state.trusted_heading
        finally:
            node.destroy_node()

    assert trusted_after_a_short_turned_fit() == pytest.approx(math.radians(16.0))
    assert trusted_after_a_short_turned_fit(
        "-p", "lane_tracking_consistency_heading_deg:=0.5") == 0.0
    # On as much row as full_evidence_length asks, a fit is never refused.
    assert trusted_after_a_short_turned_fit(
        "-p", "lane_tracking_consistency_heading_deg:=0.5",
        "-p", "lane_tracking_full_evidence_length:=1.5") == pytest.approx(math.radians(16.0))
