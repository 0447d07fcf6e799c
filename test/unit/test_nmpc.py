"""The NMPC in closed loop on simulated rows, its safety net, and its cost terms."""

from __future__ import annotations

import math
from dataclasses import replace
from functools import partial

import casadi as ca
import numpy as np
import pytest

from corridor_loop import (
    ArcCorridor,
    StraightCorridor,
    Trace,
    obstacle_clearance,
    run,
    world_to_rover,
)
from vineyard_nav.core import nmpc_config
from vineyard_nav.core.geometry import Lane, LaneMode, Line, apply_safety_margin
from vineyard_nav.core.nmpc_config import FallbackKind, NmpcConfig, VelocityLimits, naive_config
from vineyard_nav.core.nmpc_controller import NmpcController, fewer_obstacles
from vineyard_nav.core.nmpc_problem import PARKED_OBSTACLE, alignment_cost, lane_cost

# A generous wall-time cap: on two shared cores a busy moment must not turn an optimum into
# the shifted plan and make a closed-loop assertion flaky. The cap itself is tested below.
CONFIG = NmpcConfig(max_wall_time=1.0)
MARGIN = CONFIG.safety_margin
LIMITS = CONFIG.limits
# Solver tolerance on distances (the constraints are met to ~1e-4 m; samples are exact).
TOLERANCE = 2e-3


@pytest.fixture(scope="module")
def shared() -> NmpcController:
    return NmpcController(CONFIG)


@pytest.fixture
def controller(shared: NmpcController) -> NmpcController:
    shared.reset()
    return shared


def straight_lane(width: float = 1.8) -> tuple[Lane, Lane]:
    borders = Lane(Line(0.0, 0.5 * width), Line(0.0, -0.5 * width))
    return apply_safety_margin(borders, MARGIN), borders


def assert_valid_commands(trace: Trace, limits: VelocityLimits = LIMITS) -> None:
    commands = np.array(trace.commands)
    assert np.all(np.isfinite(commands))
    assert np.all(commands[:, 0] >= limits.linear_min - 1e-12)
    assert np.all(commands[:, 0] <= limits.linear_max + 1e-12)
    assert np.all(np.abs(commands[:, 1]) <= limits.angular_max + 1e-12)


def assert_converged(trace: Trace, centre: float, lateral_tolerance: float) -> None:
    laterals = np.array(trace.laterals[-20:])
    assert np.all(np.abs(laterals - centre) < lateral_tolerance), laterals
    assert np.all(np.abs(np.degrees(trace.heading_errors[-20:])) < 2.0)


def test_straight_row_converges_to_lane_centre_at_full_speed(controller):
    corridor = StraightCorridor(width=1.8)
    trace = run(controller, corridor, steps=100)
    assert_valid_commands(trace)
    assert_converged(trace, 0.0, 0.02)
    assert np.max(np.abs(trace.laterals)) <= 0.5 * corridor.width - MARGIN + TOLERANCE
    assert np.mean(np.array(trace.commands)[50:, 0]) >= 0.95 * LIMITS.linear_max
    assert not any(result.used_fallback for result in trace.results)
    # The shifted primal-dual warm start keeps steady-state solves to a few iterations.
    assert np.median([result.iterations for result in trace.results]) <= 4


def test_irregular_control_periods_still_converge(controller):
    """The warm start is shifted by the elapsed time actually reported, not a fixed dt."""
    trace = run(controller, StraightCorridor(width=1.8), steps=100, jitter=0.4)
    assert_valid_commands(trace)
    assert_converged(trace, 0.0, 0.02)
    assert not any(result.used_fallback for result in trace.results)


def test_curved_row_converges_to_lane_centre(controller):
    corridor = ArcCorridor(radius=20.0, width=1.8)
    trace = run(controller, corridor, steps=120)
    assert_valid_commands(trace)
    # The fitted straight lines of a curve sit a few cm inside it: that is the bias left.
    assert_converged(trace, 0.0, 0.06)
    assert np.max(np.abs(trace.laterals)) <= 0.5 * corridor.width - MARGIN + TOLERANCE
    assert np.mean(np.array(trace.commands)[50:, 0]) >= 0.9 * LIMITS.linear_max


def test_passes_obstacle_on_centre_line_with_clearance(controller):
    corridor = StraightCorridor(width=2.5)
    obstacle = np.array([[3.0, 0.0]])
    trace = run(controller, corridor, steps=100, obstacles=obstacle)
    assert_valid_commands(trace)
    assert obstacle_clearance(trace, obstacle) >= MARGIN - TOLERANCE
    assert trace.poses[-1][0] > 4.5, "the rover must get past the obstacle"
    assert np.max(np.abs(trace.laterals)) <= 0.5 * corridor.width - MARGIN + TOLERANCE


def test_right_lane_mode_converges_to_right_lane_centre(controller):
    corridor = StraightCorridor(width=2.5)
    trace = run(controller, corridor, steps=100, mode=LaneMode.RIGHT)
    assert_valid_commands(trace)
    # Right lane between the middle line and the right border, each moved in by R.
    right_lane_centre = 0.5 * ((0.0 - MARGIN) + (-0.5 * corridor.width + MARGIN))
    assert_converged(trace, right_lane_centre, 0.03)


def test_blocked_lane_gives_a_safe_stop(controller):
    corridor = StraightCorridor(width=1.8)
    wall = np.column_stack((np.full(19, 2.0), np.linspace(-0.9, 0.9, 19)))
    trace = run(controller, corridor, steps=80, obstacles=wall)
    assert_valid_commands(trace)
    assert obstacle_clearance(trace, wall) >= MARGIN - TOLERANCE
    # Points 0.1 m apart: between two of them the rover may get to sqrt(R^2 - 0.05^2).
    assert trace.poses[-1][0] < 2.0 - math.sqrt(MARGIN**2 - 0.05**2) + TOLERANCE
    assert np.all(np.abs(np.array(trace.commands[-10:])) < 0.02), "must end standing still"


def test_start_closer_to_a_row_than_r_is_not_infeasible(controller):
    """The keep-in constraint is soft: too close to the plants, steer back in, no stop."""
    corridor = StraightCorridor(width=1.8)
    trace = run(controller, corridor, steps=60, start=(0.0, 0.75, 0.0))
    assert_valid_commands(trace)
    assert not any(result.used_fallback for result in trace.results)
    assert abs(trace.laterals[-1]) < 0.1
    assert np.mean(np.array(trace.commands)[:, 0]) > 0.3


def test_limits_change_at_runtime_without_rebuild(controller):
    slow = VelocityLimits(linear_min=0.0, linear_max=0.2, angular_max=0.2)
    trace = run(controller, StraightCorridor(width=1.8), steps=40, limits=slow)
    assert_valid_commands(trace, slow)
    assert np.mean(np.array(trace.commands)[20:, 0]) >= 0.9 * slow.linear_max


def test_predictions_agree_across_frames(controller):
    """Stage 2 of one plan, seen from the next rover frame, is stage 1 of the next plan."""
    corridor = StraightCorridor(width=1.8)
    trace = run(controller, corridor, steps=30, start=(0.0, 0.1, 0.05))
    for index in range(10, 29):
        pose, following = trace.poses[index], trace.poses[index + 1]
        predicted = trace.results[index].trajectory[2, :2]
        world = rover_to_world(predicted, pose)
        seen_next = world_to_rover(world, following)[0]
        assert np.allclose(seen_next, trace.results[index + 1].trajectory[1, :2], atol=0.01)


def rover_to_world(point: np.ndarray, pose) -> np.ndarray:
    x, y, theta = pose
    cosine, sine = math.cos(theta), math.sin(theta)
    forward, left = point
    return np.array([x + cosine * forward - sine * left, y + sine * forward + cosine * left])


@pytest.mark.parametrize("count", [0, 1, 7, 500])
def test_any_number_of_obstacle_points(controller, count):
    lane, borders = straight_lane(2.5)
    generator = np.random.default_rng(count)
    points = np.column_stack((generator.uniform(1.5, 6.0, count), generator.uniform(-3, 3, count)))
    points = points[np.abs(points[:, 1]) > 0.5] if count > 1 else points.reshape(-1, 2)
    for _ in range(3):
        result = controller.step(lane, borders, points)
        assert np.all(np.isfinite(result.command))
        assert result.trajectory.shape == (CONFIG.horizon + 1, 3)


def test_random_inputs_always_give_finite_commands_within_limits(controller):
    generator = np.random.default_rng(7)
    for _ in range(40):
        slope = generator.uniform(-2.0, 2.0)
        width = generator.uniform(0.2, 4.0)
        offset = generator.uniform(-1.5, 1.5)
        borders = Lane(Line(slope, offset + width / 2), Line(slope, offset - width / 2))
        lane = apply_safety_margin(borders, MARGIN)
        count = int(generator.integers(0, 60))
        points = generator.uniform(-2.0, 5.0, (count, 2))
        limits = VelocityLimits(0.0, generator.uniform(0.0, 1.0), generator.uniform(0.0, 1.0))
        previous = (generator.uniform(-1, 1), generator.uniform(-1, 1))
        result = controller.step(lane, borders, points, previous, limits=limits)
        linear, angular = result.command
        assert math.isfinite(linear) and math.isfinite(angular)
        assert limits.linear_min <= linear <= limits.linear_max
        assert abs(angular) <= limits.angular_max
        assert np.all(np.isfinite(result.trajectory))


NAN = float("nan")


@pytest.mark.parametrize(
    ("arguments", "status"),
    [
        ({"lane": Lane(Line(NAN, 0.5), Line(0.0, -0.5))}, nmpc_config.INVALID_LANE),
        ({"row_borders": Lane(Line(0.0, NAN), Line(0.0, -0.9))}, nmpc_config.INVALID_ROW_BORDERS),
        ({"obstacles": np.array([[1.0, NAN]])}, nmpc_config.INVALID_OBSTACLES),
        ({"obstacles": np.ones((3, 3))}, nmpc_config.INVALID_OBSTACLES),
        ({"previous_command": (NAN, 0.0)}, nmpc_config.INVALID_PREVIOUS_COMMAND),
        ({"elapsed": NAN}, nmpc_config.INVALID_ELAPSED),
        ({"limits": VelocityLimits(0.1, 0.5, 0.5)}, nmpc_config.INVALID_LIMITS),
        ({"limits": VelocityLimits(0.0, NAN, 0.5)}, nmpc_config.INVALID_LIMITS),
        ({"limits": (0.0, 0.5, 0.5)}, nmpc_config.INVALID_LIMITS),
    ],
)
def test_invalid_inputs_give_a_stop_naming_the_problem(controller, arguments, status):
    lane, borders = straight_lane()
    call = {"lane": lane, "row_borders": borders, "obstacles": np.zeros((0, 2)), **arguments}
    controller.step(lane, borders)
    result = controller.step(**call)
    assert result.command == (0.0, 0.0)
    assert result.status == status
    assert result.fallback is FallbackKind.STOP
    assert not result.success


class FailingSolver:
    """Stands in for IPOPT: returns its iterate but reports a failure (or raises)."""

    def __init__(self, solver, status: str = "Maximum_WallTime_Exceeded", error=None):
        self.solver, self.status, self.error = solver, status, error

    def __call__(self, **arguments):
        if self.error:
            raise self.error
        output = self.solver(**arguments)
        if self.status == "nan":
            output["x"] = output["x"] * NAN
        return output

    def stats(self):
        return {"return_status": self.status, "success": False, "iter_count": 7}


@pytest.mark.parametrize(
    "failure",
    [
        {"status": "Infeasible_Problem_Detected"},
        {"status": "nan"},
        {"error": RuntimeError("solver crashed")},
    ],
)
def test_solver_failure_gives_shifted_plan_then_stop(controller, monkeypatch, failure):
    lane, borders = straight_lane()
    for _ in range(5):
        controller.step(lane, borders, elapsed=0.1)
    controller.step(lane, borders, elapsed=0.1)
    planned = controller._plan.controls.copy()
    for name in ("_warm_solver", "_cold_solver", "_standstill_solver"):
        monkeypatch.setattr(controller, name, FailingSolver(getattr(controller, name), **failure))
    steps = CONFIG.fallback_plan_steps
    results = [controller.step(lane, borders, elapsed=0.1) for _ in range(steps + 2)]
    for index, result in enumerate(results[:steps]):
        assert result.fallback is FallbackKind.SHIFTED_PLAN
        assert not result.success
        assert result.command == pytest.approx(LIMITS.clip(*planned[index + 1]), abs=1e-12)
    for result in results[steps:]:
        assert result.fallback is FallbackKind.STOP
        assert result.command == (0.0, 0.0)


def fail_every_solve(controller, monkeypatch, status="Infeasible_Problem_Detected"):
    for name in ("_warm_solver", "_cold_solver", "_standstill_solver"):
        monkeypatch.setattr(controller, name,
                            FailingSolver(getattr(controller, name), status=status))


def test_plan_ages_by_real_time_and_stops_at_any_frame_rate(controller, monkeypatch):
    """At 30 Hz (a third of dt per frame) the shifted plan still ages: after
    fallback_plan_steps * dt of real time without a fresh optimum the answer is a stop."""
    lane, borders = straight_lane()
    frame = 1.0 / 30.0
    for _ in range(10):
        controller.step(lane, borders, elapsed=frame)
    fail_every_solve(controller, monkeypatch)
    results = [controller.step(lane, borders, elapsed=frame) for _ in range(40)]
    kinds = [result.fallback for result in results]
    assert FallbackKind.STOP in kinds
    first_stop = kinds.index(FallbackKind.STOP)
    assert set(kinds[:first_stop]) == {FallbackKind.SHIFTED_PLAN}
    assert set(kinds[first_stop:]) == {FallbackKind.STOP}
    allowed = CONFIG.fallback_plan_steps * CONFIG.time_step
    assert first_stop * frame <= allowed + 1e-9 < (first_stop + 1) * frame


def test_a_fast_loop_shifts_the_plan_one_stage_every_third_frame(controller, monkeypatch):
    """The fraction of a stage each 30 Hz frame is carried over: the shifted plan's stage 0
    is the one nearest to now, so its command is planned[round(k / 3)] after k frames."""
    lane, borders = straight_lane()
    frame = 1.0 / 30.0
    for _ in range(10):
        controller.step(lane, borders, elapsed=frame)
    planned = controller._plan.controls.copy()
    fail_every_solve(controller, monkeypatch)
    for k in range(1, 13):
        result = controller.step(lane, borders, elapsed=frame)
        assert result.fallback is FallbackKind.SHIFTED_PLAN
        assert result.command == pytest.approx(LIMITS.clip(*planned[round(k / 3)]), abs=1e-12)


def test_shifted_plan_is_not_used_into_a_new_obstacle(controller, monkeypatch):
    lane, borders = straight_lane()
    for _ in range(5):
        controller.step(lane, borders, elapsed=0.1)
    for name in ("_warm_solver", "_cold_solver", "_standstill_solver"):
        monkeypatch.setattr(controller, name, FailingSolver(getattr(controller, name)))
    result = controller.step(lane, borders, np.array([[0.5, 0.0]]), elapsed=0.1)
    assert result.fallback is FallbackKind.STOP
    assert result.command == (0.0, 0.0)


def test_capped_solve_uses_its_iterate_when_the_rollout_is_safe(controller, monkeypatch):
    """A wall-time cap on a busy machine: the iterate drives on instead of a stop."""
    lane, borders = straight_lane()
    for _ in range(5):
        controller.step(lane, borders, elapsed=0.1)
    for name in ("_warm_solver", "_cold_solver", "_standstill_solver"):
        monkeypatch.setattr(controller, name, FailingSolver(getattr(controller, name)))
    for _ in range(CONFIG.fallback_plan_steps + 3):  # never runs out, unlike a shifted plan
        result = controller.step(lane, borders, elapsed=0.1)
        assert result.fallback is FallbackKind.CAPPED_ITERATE and not result.success
        assert result.command[0] > 0.1
        assert LIMITS.clip(*result.command) == result.command


def test_capped_iterate_into_an_obstacle_is_refused(controller, monkeypatch):
    """An iterate whose rollout comes within R of a point is not used: the shifted plan is
    checked the same way, so the answer is a stop."""
    lane, borders = straight_lane()
    for _ in range(5):
        controller.step(lane, borders, elapsed=0.1)

    class Straight(FailingSolver):
        def __call__(self, **arguments):  # an iterate that drives straight at full speed
            output = self.solver(**arguments)
            x = np.array(output["x"]).reshape(-1)
            x[controller._layout.control_index[:, 0]] = LIMITS.linear_max
            x[controller._layout.control_index[:, 1]] = 0.0
            output["x"] = ca.DM(x)
            return output

    for name in ("_warm_solver", "_cold_solver", "_standstill_solver"):
        monkeypatch.setattr(controller, name, Straight(getattr(controller, name)))
    result = controller.step(lane, borders, np.array([[1.0, 0.0]]), elapsed=0.1)
    assert result.fallback is FallbackKind.STOP
    assert result.command == (0.0, 0.0)


def test_real_iteration_cap_answers_safely():
    """One IPOPT iteration from a cold start: a capped iterate whose rollout keeps R from the
    point, or a stop; never an unchecked plan."""
    capped = NmpcController(NmpcConfig(max_iterations=1, warm_up=False))
    lane, borders = straight_lane()
    point = np.array([[1.0, 0.1]])
    result = capped.step(lane, borders, point)
    assert result.status == "Maximum_Iterations_Exceeded"
    assert result.fallback in (FallbackKind.CAPPED_ITERATE, FallbackKind.STOP)
    if result.fallback is FallbackKind.CAPPED_ITERATE:
        distances = np.hypot(*(result.trajectory[1:, :2] - point[0]).T)
        assert distances.min() >= capped.config.safety_margin - 1e-3


def evaluate(function, theta: float, slope: float = 0.0, y: float = 0.0) -> float:
    state = ca.DM([0.0, y, math.cos(theta / 2), math.sin(theta / 2)])
    lane = ca.DM([slope, 0.5, slope, -0.5])
    return float(function(state, lane))


def test_alignment_cost_is_smooth_with_one_minimum_at_alignment():
    cost = alignment_cost
    for slope in (0.0, 0.5, -3.0):
        thetas = np.linspace(-math.pi, math.pi, 721)
        values = np.array([evaluate(cost, theta, slope) for theta in thetas])
        assert np.all(np.isfinite(values)) and np.all(values >= -1e-12)
        assert thetas[values.argmin()] == pytest.approx(math.atan(slope), abs=0.01)
        assert evaluate(cost, math.pi / 2, slope) < 4.0 + 1e-9
    # Near alignment with a row straight ahead it equals the paper's (a_avg - tan theta)^2.
    for theta in (0.01, -0.03):
        assert evaluate(cost, theta) == pytest.approx(math.tan(theta) ** 2, rel=2e-3)


def test_lane_cost_is_zero_on_the_centre_and_one_on_the_lines(shared):
    cost = partial(lane_cost, minimum_width=shared.config.minimum_lane_width)
    assert evaluate(cost, 0.0, y=0.0) == pytest.approx(0.0)
    assert evaluate(cost, 0.0, y=0.5) == pytest.approx(1.0)
    assert evaluate(cost, 0.0, y=-0.5) == pytest.approx(1.0)
    crossed = ca.DM([0.0, -0.5, 0.0, 0.5])  # lines swapped: width floored, never singular
    value = float(cost(ca.DM([0.0, 0.2, 1.0, 0.0]), crossed))
    assert math.isfinite(value)


@pytest.mark.parametrize(
    "change",
    [
        {"horizon": 1},
        {"time_step": 0.0},
        {"safety_margin": -0.1},
        {"limits": VelocityLimits(0.1, 0.5, 0.5)},
        {"symbolic": "sympy"},
        {"lane_weight": -1.0},
    ],
)
def test_config_validate_rejects_bad_settings(change):
    with pytest.raises(ValueError):
        NmpcConfig(**change).validate()


def test_fatrop_layout_drives_the_same_loop(controller):
    fatrop = NmpcController(replace(CONFIG, solver="fatrop"))
    corridor = StraightCorridor(width=2.5)
    obstacle = np.array([[3.0, 0.0]])
    reference = run(controller, corridor, steps=60, obstacles=obstacle)
    trace = run(fatrop, corridor, steps=60, obstacles=obstacle)
    assert_valid_commands(trace)
    assert obstacle_clearance(trace, obstacle) >= MARGIN - TOLERANCE
    assert not any(result.used_fallback for result in trace.results)
    assert np.allclose(trace.positions(), reference.positions(), atol=0.01)


def test_fatrop_iteration_cap_stops_without_a_plan():
    capped = NmpcController(NmpcConfig(solver="fatrop", max_iterations=1, warm_up=False))
    lane, borders = straight_lane()
    result = capped.step(lane, borders, np.array([[1.0, 0.1]]))
    assert result.fallback is FallbackKind.STOP
    assert result.command == (0.0, 0.0)


def test_naive_setup_solves_the_same_problem():
    """The bench's baseline (MX, no expand, cold, all points) must agree with ours."""
    points = np.array([[1.5, 0.5], [2.0, -0.6], [2.6, 0.45], [3.1, -0.5], [4.0, 0.0]])
    short = {"horizon": 10, "max_wall_time": 1.0}
    ours = run(NmpcController(NmpcConfig(**short)), StraightCorridor(2.2), 25, obstacles=points)
    naive_controller = NmpcController(naive_config(len(points), **short))
    naive = run(naive_controller, StraightCorridor(2.2), 25, obstacles=points)
    assert np.allclose(ours.positions(), naive.positions(), atol=2e-3)


def test_bench_runs_and_formats_a_table():
    from vineyard_nav.tools.benchmarks import bench_nmpc

    result = bench_nmpc.run(horizons=(10,), obstacle_counts=(5,), steps=8)
    (row,) = result["rows"]
    # A solve that hit the 50 ms wall-time cap on a busy machine answers with the shifted
    # plan, and then the trajectories may part; otherwise they must coincide.
    if row["ours"]["fallbacks"] == 0:
        assert row["max_position_difference_m"] < 0.01
    assert row["ours"]["median_ms"] > 0.0 and row["naive"]["median_ms"] > 0.0
    table = bench_nmpc.format_table(result)
    assert "| 10 | 5 |" in table and "naive" in table and "FATROP" in table


def test_a_rover_at_rest_solves_cold_with_the_longer_standstill_cap(monkeypatch):
    """A stop in front of an obstacle must not be followed by cold solves that the 50 ms
    cap cuts every time: at rest the cold solve gets standstill_wall_time."""
    controller = NmpcController(NmpcConfig(warm_up=False))
    assert controller.config.standstill_wall_time > controller.config.max_wall_time
    used = []
    for name in ("_warm_solver", "_cold_solver", "_standstill_solver"):
        solver = getattr(controller, name)

        def recording(solver=solver, name=name, **arguments):
            used.append(name)
            return solver(**arguments)

        monkeypatch.setattr(controller, name, type("Recorder", (), {
            "__call__": staticmethod(recording), "stats": staticmethod(solver.stats)})())
    lane, borders = straight_lane()
    controller.step(lane, borders, np.zeros((0, 2)))  # at rest, no plan: standstill solve
    controller.step(lane, borders, np.zeros((0, 2)))  # moving, warm from the shifted plan
    assert used[0] == "_standstill_solver" and used[-1] == "_warm_solver", used


class CappedWithEverySlot:
    """Stands in for IPOPT in dense clutter: a solve with every obstacle slot of a stage in
    use runs into the wall-time cap with an iterate that cannot be used; a reduced one
    converges."""

    def __init__(self, solver, config: NmpcConfig, layout):
        self.solver, self.config, self.layout, self.capped = solver, config, layout, False

    def __call__(self, **arguments):
        output = self.solver(**arguments)
        size = self.config.horizon * self.config.obstacles_per_stage * 3
        slots = np.asarray(arguments["p"]).ravel()[-size:].reshape(
            self.config.horizon, self.config.obstacles_per_stage, 3)
        self.capped = bool(np.any(slots[:, -1, 0] > -49.0))
        if self.capped:  # an iterate turning hard into the left border: its rollout is refused
            x = np.array(output["x"]).reshape(-1)
            x[self.layout.control_index[:, 0]] = LIMITS.linear_max
            x[self.layout.control_index[:, 1]] = LIMITS.angular_max
            output["x"] = ca.DM(x)
        return output

    def stats(self):
        if self.capped:
            return {"return_status": "Maximum_WallTime_Exceeded", "success": False,
                    "iter_count": 7}
        return self.solver.stats()


def test_a_capped_solve_retries_with_fewer_points_instead_of_stopping(controller, monkeypatch):
    """Dense cover crop: solves cut by the cap are answered by the reduced retry, step after
    step, instead of the shifted plan running out into a stop."""
    lane, borders = straight_lane()
    clutter = np.array([[x, y] for x in (0.6, 0.8, 1.0, 1.2) for y in (-0.7, -0.62, 0.62, 0.7)])
    for _ in range(5):
        controller.step(lane, borders, clutter, elapsed=0.1)
    hits, degraded = controller.cap_hits, controller.degraded_solves
    for name in ("_warm_solver", "_cold_solver", "_standstill_solver"):
        monkeypatch.setattr(controller, name,
                            CappedWithEverySlot(getattr(controller, name), CONFIG,
                                                controller._layout))
    steps = CONFIG.fallback_plan_steps + 3
    for _ in range(steps):
        result = controller.step(lane, borders, clutter, elapsed=0.1)
        assert result.fallback in (FallbackKind.NONE, FallbackKind.CAPPED_ITERATE)
        assert result.status.startswith("degraded:")
        assert result.command[0] > 0.1
        distances = np.hypot(*(result.trajectory[1:, None, :2] - clutter[None]).transpose(2, 0, 1))
        assert distances.min() >= CONFIG.obstacle_radius - TOLERANCE
    assert controller.cap_hits - hits == steps
    assert controller.degraded_solves - degraded == steps


def test_fewer_obstacles_parks_the_farthest_slots():
    horizon, slots = CONFIG.horizon, CONFIG.obstacles_per_stage
    selection = np.tile(np.arange(slots, dtype=float)[None, :, None], (horizon, 1, 3))
    reduced = fewer_obstacles(CONFIG, selection.ravel(), 0.5).reshape(horizon, slots, 3)
    keep = slots // 2
    assert np.array_equal(reduced[:, :keep], selection[:, :keep])
    assert np.all(reduced[:, keep:, 0] == PARKED_OBSTACLE[0])
    assert np.all(reduced[:, keep:, 2] == pytest.approx(CONFIG.obstacle_radius**2))


def test_bent_lane_plans_along_a_12_m_arc(controller):
    """At 1 m/s the 2 m plan on a straight tangent leaves a 12 m radius row by 0.16 m; with
    the bend it follows the arc."""
    radius, fast = 12.0, VelocityLimits(0.0, 1.0, 1.0)
    lane, borders = straight_lane(1.5)
    for bend, worst in ((0.0, None), (0.5 / radius, 0.03)):
        controller.reset()
        for _ in range(3):
            result = controller.step(lane, borders, None, previous_command=(1.0, 1.0 / radius),
                                     elapsed=0.0, limits=fast, bend=bend)
        assert result.success
        x, y = result.trajectory[:, 0], result.trajectory[:, 1]
        error = np.abs(y - (radius - np.sqrt(radius**2 - x**2))).max()
        if worst is None:
            assert error > 0.1  # the straight plan, which the bend must improve on
        else:
            assert error <= worst
            assert result.command[1] == pytest.approx(1.0 / radius, abs=0.03)


def test_non_finite_bend_is_a_stop(controller):
    lane, borders = straight_lane()
    result = controller.step(lane, borders, None, bend=math.nan)
    assert result.command == (0.0, 0.0)
    assert result.status == nmpc_config.INVALID_LANE


def test_wide_lane_pulls_to_its_centre_as_hard_as_a_centring_width_lane():
    """C_lane's pull per metre of offset does not fall with the lane's width beyond
    centring_width (the paper's form divides by the width, and a 3 m lane barely centres)."""
    state = ca.DM([1.0, 0.15, 1.0, 0.0])

    def cost(width: float, centring_width: float = math.inf) -> float:
        lane = ca.DM([0.0, 0.5 * width, 0.0, -0.5 * width])
        return float(lane_cost(state, lane, 0.1, centring_width))

    assert cost(2.8, 2.0) == pytest.approx(cost(2.0))
    assert cost(1.9, 2.0) == pytest.approx(cost(1.9))  # narrower lanes unchanged
    assert cost(2.8) < 0.6 * cost(2.0)  # the paper's width-relative form


def test_offset_in_a_wide_lane_halves_within_six_seconds(controller):
    """The paper's width-relative C_lane leaves 0.2 of the 0.3 m here after 6 s."""
    corridor = StraightCorridor(width=3.4)
    trace = run(controller, corridor, steps=60, start=(0.0, 0.3, 0.0))
    assert_valid_commands(trace)
    assert abs(trace.laterals[-1]) <= 0.15
