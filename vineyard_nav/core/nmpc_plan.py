"""The NMPC's plan between two steps: a primal-dual iterate, how it ages and shifts.

Nothing is localised, so a plan is only meaningful in the rover frame of the step that
solved it. Before the next solve it is moved into the new rover frame (by the command
applied meanwhile) and shifted by the time that passed, so that it warm-starts the solver
and, while young, stands in for a failed solve; with no plan, a constant-command rollout
is the cold guess.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.nmpc_config import NmpcConfig, VelocityLimits
from vineyard_nav.core.pose import (
    ORIGIN_POSE,
    half_angle_state,
    integrate_pose,
    pose_of_state,
    rotate_half_angle,
    to_frame,
)
from vineyard_nav.core.unicycle import CONTROL_SIZE, ORIGIN_STATE, STATE_SIZE

# Rounding allowed on a plan's accumulated age before it counts as too old [s].
AGE_TOLERANCE = 1e-9


@dataclass(slots=True)
class Plan:
    """A primal-dual iterate in the rover frame of one step, ready to warm start the next."""

    states: np.ndarray  # (N + 1, 4)
    controls: np.ndarray  # (N, 2)
    slacks: np.ndarray  # (N,)
    state_duals: np.ndarray  # (N + 1, 4) bound multipliers
    control_duals: np.ndarray  # (N, 2)
    slack_duals: np.ndarray  # (N,)
    constraint_duals: np.ndarray  # (N, stride of one stage's constraints)
    # Real time since this plan was an optimum [s] (0: fresh): what the fallback limits.
    age: float = 0.0
    # Stages shifted out since the optimum, and the time since stage 0 not shifted out yet
    # [s] (the rounding remainder, within half a time step either way): frames faster than
    # 1 / dt then still shift, one stage every few frames.
    stages_shifted: int = 0
    lag: float = 0.0


def young(plan: Plan, config: NmpcConfig) -> bool:
    """At most fallback_plan_steps * dt of real time since the plan was an optimum,
    whatever the frame rate: old enough, it no longer stands in for a solve."""
    return plan.age <= config.fallback_plan_steps * config.time_step + AGE_TOLERANCE


def rollout(controls: np.ndarray, time_step: float) -> np.ndarray:
    """The (N + 1, 4) states the unicycle model drives through from the origin under
    `controls` (N, 2), each held for one time step."""
    pose = ORIGIN_POSE
    states = [ORIGIN_STATE]
    for linear, angular in controls:
        pose = integrate_pose(pose, float(linear), float(angular), time_step)
        states.append(half_angle_state(pose))
    return np.array(states, dtype=float)


def shifted_plan(plan: Plan | None, applied: Sequence[float], elapsed: float,
                 config: NmpcConfig) -> Plan | None:
    """The last plan moved into the new rover frame and shifted by the elapsed time.

    The rover moved by the applied command for `elapsed` seconds; the old plan's states
    are re-expressed relative to that pose, and stages shift so that stage 0 is the one
    nearest to now: by round((lag + elapsed) / dt), the remainder carried to the next
    step. The tail repeats the last control; duals shift with their stages. None when
    there is no plan or it would be shifted past its horizon.
    """
    if plan is None:
        return None
    since = plan.lag + elapsed
    shift = round(since / config.time_step)
    if plan.stages_shifted + shift > config.horizon:
        return None
    pose = integrate_pose(ORIGIN_POSE, float(applied[0]), float(applied[1]), elapsed)
    states = extended_states(plan, shift, config)
    moved = np.empty_like(states)
    moved[:, 0:2] = to_frame(states[:, 0:2], pose)
    moved[:, 2:4] = rotate_half_angle(states[:, 2:4], pose[2])
    moved[0] = ORIGIN_STATE
    keep = np.minimum(np.arange(config.horizon) + shift, config.horizon - 1)
    keep_states = np.minimum(np.arange(config.horizon + 1) + shift, config.horizon)
    return Plan(
        states=moved,
        controls=plan.controls[keep],
        slacks=plan.slacks[keep],
        state_duals=plan.state_duals[keep_states],
        control_duals=plan.control_duals[keep],
        slack_duals=plan.slack_duals[keep],
        constraint_duals=plan.constraint_duals[keep],
        age=plan.age + elapsed,
        stages_shifted=plan.stages_shifted + shift,
        lag=since - shift * config.time_step,
    )


def extended_states(plan: Plan, shift: int, config: NmpcConfig) -> np.ndarray:
    """States from stage `shift` on, extended past the horizon with the last control."""
    horizon, dt = config.horizon, config.time_step
    pose = pose_of_state(plan.states[-1])
    linear, angular = (float(value) for value in plan.controls[-1])
    extra = []
    for _ in range(shift):
        pose = integrate_pose(pose, linear, angular, dt)
        extra.append(half_angle_state(pose))
    states = np.vstack([plan.states, *extra]) if extra else plan.states
    return states[shift : shift + horizon + 1]


def cold_guess(applied: Sequence[float], limits: VelocityLimits, config: NmpcConfig,
               constraint_stride: int) -> Plan:
    """A constant-command rollout, zero duals: cruise at half speed if the rover stands
    still, so the solver does not start from the trivial stop."""
    horizon = config.horizon
    linear, angular = limits.clip(float(applied[0]), float(applied[1]))
    if abs(linear) < 0.05:
        linear = 0.5 * limits.linear_max
    controls = np.tile([linear, angular], (horizon, 1))
    return Plan(
        states=rollout(controls, config.time_step),
        controls=controls,
        slacks=np.zeros(horizon),
        state_duals=np.zeros((horizon + 1, STATE_SIZE)),
        control_duals=np.zeros((horizon, CONTROL_SIZE)),
        slack_duals=np.zeros(horizon),
        constraint_duals=np.zeros((horizon, constraint_stride)),
    )
