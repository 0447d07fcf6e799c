"""The parameter schema: every core setting is documented and bounded where it is declared."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from vineyard_nav.core.approach_config import TargetApproachConfig
from vineyard_nav.core.baseline import BaselineConfig
from vineyard_nav.core.collision_guard_config import CollisionGuardConfig
from vineyard_nav.core.fallback import FallbackConfig
from vineyard_nav.core.lane_tracking import LaneTrackerConfig
from vineyard_nav.core.nmpc_config import NmpcConfig
from vineyard_nav.core.obstacle_memory import ObstacleMemoryConfig
from vineyard_nav.core.odometry import OdometryConfig
from vineyard_nav.core.row_fitting import RowFitterConfig
from vineyard_nav.core.sensor_model import SensorModelConfig
from vineyard_nav.core.targets import TargetDetectorConfig
from vineyard_nav.core.visibility import VisibilityConfig
from vineyard_nav.parameters import (
    check_settings,
    dataclass_specs,
    setting,
    undescribed_fields,
)
from vineyard_nav.supervision.supervisor_config import SupervisorConfig

CONFIGS = (RowFitterConfig, ObstacleMemoryConfig, NmpcConfig, LaneTrackerConfig,
           FallbackConfig, TargetApproachConfig, TargetDetectorConfig, SupervisorConfig,
           CollisionGuardConfig, SensorModelConfig, VisibilityConfig, OdometryConfig,
           BaselineConfig)


@pytest.mark.parametrize("config_type", CONFIGS, ids=lambda config: config.__name__)
def test_every_declarable_field_says_why_it_exists(config_type):
    assert undescribed_fields(config_type) == []
    for spec in dataclass_specs(config_type):
        assert len(spec.description) > 20, spec.name


@pytest.mark.parametrize("config_type", CONFIGS, ids=lambda config: config.__name__)
def test_every_numeric_setting_has_both_bounds_around_its_default(config_type):
    for spec in dataclass_specs(config_type):
        if isinstance(spec.default, bool) or not isinstance(spec.default, int | float):
            continue
        assert spec.minimum is not None and spec.maximum is not None, spec.name
        assert spec.minimum <= spec.default <= spec.maximum, spec.name
        if isinstance(spec.default, int):  # ROS integer ranges have integer ends
            assert float(spec.minimum).is_integer() and float(spec.maximum).is_integer()


@pytest.mark.parametrize("config_type", CONFIGS, ids=lambda config: config.__name__)
def test_defaults_pass_their_own_settings(config_type):
    config = config_type()
    check_settings(config)
    config.validate()


@dataclass(frozen=True)
class _Example:
    documented: float = setting(1.0, "A documented setting with a range.",
                                minimum=0.0, maximum=2.0)
    undocumented: int = 3


def test_a_declarable_field_without_a_description_is_refused():
    with pytest.raises(TypeError, match="undocumented"):
        dataclass_specs(_Example)
    assert undescribed_fields(_Example) == ["undocumented"]


@pytest.mark.parametrize("value", [2.5, -0.1, math.nan, "1.0"])
def test_check_settings_names_the_field_outside_its_setting(value):
    with pytest.raises(ValueError, match="documented"):
        check_settings(_Example(documented=value))
