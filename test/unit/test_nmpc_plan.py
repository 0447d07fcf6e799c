"""The NMPC's plan between steps: moved into the next rover frame, shifted, aged, guessed."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from vineyard_nav.core.nmpc_config import NmpcConfig, VelocityLimits
from vineyard_nav.core.nmpc_plan import (
    Plan,
    cold_guess,
    rollout,
    shifted_plan,
    young,
)

CONFIG = NmpcConfig()
DT = CONFIG.time_step
STRIDE = 3  # constraints of one stage; any width shifts the same way


def turning_plan(linear: float = 0.4, angular: float = 0.3) -> Plan:
    """A plan on an arc, every stage's duals numbered by its stage so shifts show."""
    horizon = CONFIG.horizon
    stages = np.arange(horizon, dtype=float)
    return replace(
        cold_guess((linear, angular), CONFIG.limits, CONFIG, STRIDE),
        control_duals=np.column_stack((stages, stages)),
        constraint_duals=np.tile(stages[:, None], (1, STRIDE)),
        state_duals=np.tile(np.arange(horizon + 1, dtype=float)[:, None], (1, 4)))


def test_the_rollout_of_a_constant_command_is_a_straight_line_at_its_speed():
    states = rollout(np.tile([0.4, 0.0], (5, 1)), DT)
    assert states.shape == (6, 4)
    assert states[:, 0] == pytest.approx(0.04 * np.arange(6))
    assert states[:, 1] == pytest.approx(np.zeros(6))
    assert states[:, 2:4] == pytest.approx(np.tile([1.0, 0.0], (6, 1)))


def test_a_cold_guess_from_standstill_cruises_at_half_speed_within_the_limits():
    limits = VelocityLimits(0.0, 0.4, 0.5)
    standing = cold_guess((0.0, 2.0), limits, CONFIG, STRIDE)
    assert standing.controls == pytest.approx(np.tile([0.2, 0.5], (CONFIG.horizon, 1)))
    assert standing.states.shape == (CONFIG.horizon + 1, 4)
    assert standing.constraint_duals.shape == (CONFIG.horizon, STRIDE)
    assert not np.any(standing.state_duals) and standing.age == 0.0
    fast = cold_guess((3.0, -0.1), limits, CONFIG, STRIDE)
    assert fast.controls[0] == pytest.approx([0.4, -0.1])


def test_no_plan_shifts_to_no_plan():
    assert shifted_plan(None, (0.4, 0.0), DT, CONFIG) is None


def test_one_time_step_later_stage_one_is_the_new_origin_and_the_duals_follow():
    """The rover drove the plan's first command for dt: the plan seen from there starts at
    the rover, its old stage 2 is its stage 1, and each dual moved with its stage."""
    plan = turning_plan()
    shifted = shifted_plan(plan, plan.controls[0], DT, CONFIG)
    assert shifted is not None
    assert shifted.stages_shifted == 1 and shifted.age == pytest.approx(DT)
    assert shifted.lag == pytest.approx(0.0, abs=1e-12)
    assert shifted.states[0] == pytest.approx([0.0, 0.0, 1.0, 0.0])
    # On a constant arc every stage looks the same from one stage further on.
    assert shifted.states[:-1] == pytest.approx(plan.states[:-1], abs=1e-9)
    assert shifted.control_duals[:, 0] == pytest.approx(
        np.minimum(np.arange(CONFIG.horizon) + 1, CONFIG.horizon - 1))
    assert shifted.state_duals[:, 0] == pytest.approx(
        np.minimum(np.arange(CONFIG.horizon + 1) + 1, CONFIG.horizon))
    # The tail repeats the last control.
    assert shifted.controls[-1] == pytest.approx(plan.controls[-1])


def test_frames_faster_than_a_time_step_carry_the_remainder_until_a_stage_shifts():
    plan = turning_plan()
    shifts = []
    for _ in range(6):
        plan = shifted_plan(plan, (0.4, 0.3), DT / 3.0, CONFIG)
        assert plan is not None
        shifts.append(plan.stages_shifted)
        assert abs(plan.lag) <= 0.5 * DT + 1e-12
    assert shifts == [0, 1, 1, 1, 2, 2]
    assert plan.age == pytest.approx(2.0 * DT)


def test_a_plan_shifted_past_its_horizon_is_gone():
    plan = replace(turning_plan(), stages_shifted=CONFIG.horizon - 1)
    assert shifted_plan(plan, (0.4, 0.3), DT, CONFIG) is not None
    assert shifted_plan(plan, (0.4, 0.3), 2.0 * DT, CONFIG) is None


def test_a_plan_is_young_up_to_fallback_plan_steps_time_steps_of_real_time():
    limit = CONFIG.fallback_plan_steps * DT
    assert young(replace(turning_plan(), age=limit), CONFIG)
    assert not young(replace(turning_plan(), age=limit + 1e-6), CONFIG)
    assert young(replace(turning_plan(), age=0.0), CONFIG)


def test_the_moved_plan_is_the_old_plan_seen_from_where_the_rover_drove():
    """A stop held for dt leaves the rover in place: the states stay, shifted a stage."""
    plan = turning_plan()
    shifted = shifted_plan(plan, (0.0, 0.0), DT, CONFIG)
    assert shifted is not None
    assert shifted.states[1:-1, 0:2] == pytest.approx(plan.states[2:, 0:2], abs=1e-12)
    headings = 2.0 * np.arctan2(shifted.states[:, 3], shifted.states[:, 2])
    expected = 2.0 * np.arctan2(plan.states[2:, 3], plan.states[2:, 2])
    assert headings[1:-1] == pytest.approx(expected, abs=1e-12)
    assert math.isclose(float(shifted.states[0, 2]), 1.0)
