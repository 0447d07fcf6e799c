"""The settings a top speed implies: the paper's speed keeps every default, a faster rover
looks as far ahead in time and never less far in distance, and config/jackal_fast.yaml is
exactly what the function derives at 1.0 m/s."""

from __future__ import annotations

import pytest
import yaml

from conftest import REPOSITORY
from vineyard_nav.core.collision_guard_config import CollisionGuardConfig
from vineyard_nav.core.nmpc_config import NmpcConfig
from vineyard_nav.core.row_fitting import RowFitterConfig
from vineyard_nav.core.speed_settings import (
    guard_zone,
    lockstep_overrides,
    node_parameters,
    speed_settings,
)
from vineyard_nav.supervision.supervisor_config import SupervisorConfig


def test_the_papers_speed_keeps_every_default():
    settings = speed_settings(0.4)
    assert settings.horizon == NmpcConfig().horizon
    assert settings.time_step == NmpcConfig().time_step
    assert settings.exit_speed == SupervisorConfig().exit_speed
    assert settings.guard_front_range == CollisionGuardConfig().front_range
    assert settings.perception_range == RowFitterConfig().x_max


@pytest.mark.parametrize("speed", [0.2, 0.4, 0.7, 1.0, 1.5, 2.0])
def test_the_horizon_looks_two_seconds_and_at_least_as_far_as_at_the_papers_speed(speed):
    settings = speed_settings(speed)
    assert settings.horizon_time >= 2.0 - 1e-9
    assert settings.look_ahead >= 0.8 - 1e-9 or settings.horizon == 40


@pytest.mark.parametrize("speed", [0.4, 1.0, 2.0])
def test_the_guard_sees_past_its_own_zones_at_full_speed(speed):
    settings = speed_settings(speed)
    config = CollisionGuardConfig()
    zone = (config.stopping_distance(speed) + config.stop_margin
            + config.slowdown_time * speed + config.slowdown_margin)
    assert guard_zone(speed) == pytest.approx(zone)
    assert settings.guard_front_range >= zone + 0.99


def test_a_speed_that_is_not_positive_is_refused():
    with pytest.raises(ValueError):
        speed_settings(0.0)


def test_jackal_fast_yaml_is_what_the_speed_implies():
    document = yaml.safe_load((REPOSITORY / "config" / "jackal_fast.yaml").read_text())
    shipped = {key: value["ros__parameters"] for key, value in document.items()}
    assert shipped == node_parameters(speed_settings(1.0))


def test_the_lockstep_overrides_match_the_node_parameters():
    settings = speed_settings(1.0)
    overrides = lockstep_overrides(settings)
    parameters = node_parameters(settings)
    assert overrides["max_linear_speed"] == parameters["/**"]["max_linear_speed"]
    assert overrides["nmpc"]["horizon"] == parameters["/**/nmpc_controller"]["horizon"]
    assert overrides["supervisor"]["exit_speed"] == parameters["/**/supervisor"]["exit_speed"]
    # The baseline's node reads the shared max_linear_speed; in lock-step it is passed on.
    assert overrides["baseline"]["linear_speed"] == parameters["/**"]["max_linear_speed"]


def test_several_speeds_are_one_eval_run_with_the_speed_in_each_row():
    from vineyard_nav.cli import build_parser
    from vineyard_nav.tools.evaluation.evaluate import _speeds, speed_label

    arguments = build_parser().parse_args(["eval", "--speed", "1.0", "0.4"])
    speeds = _speeds(arguments.speed)
    assert speeds == (1.0, 0.4)
    assert [speed_label("straight_1p5", v, speeds) for v in speeds] == [
        "straight_1p5 @ 1 m/s", "straight_1p5 @ 0.4 m/s"]
    single = _speeds(build_parser().parse_args(["eval", "--speed", "1.0"]).speed)
    assert speed_label("straight_1p5", 1.0, single) == "straight_1p5"
    assert _speeds(build_parser().parse_args(["eval"]).speed) == (None,)
