"""Position-agnostic NMPC of the paper: follow the lane seen by the camera, avoid obstacle points.

Every solve lives in the CURRENT rover frame (x forward, y left), rover at the origin heading
along x; nothing is localised. The problem (core.nmpc_problem) is built once and all per-step
data enter as parameters or bounds, so a step is one warm-started IPOPT call (or FATROP,
behind a config switch) plus a little numpy. Whatever happens inside, `step` returns a finite
command within the current limits: the optimum, the iterate of a capped solve whose rollout
is safe, the previous plan shifted by the time since it was an optimum, or a stop.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.core.nmpc_config import (
    CAPPED_STATUSES,
    INVALID_ELAPSED,
    INVALID_LANE,
    INVALID_LIMITS,
    INVALID_OBSTACLES,
    INVALID_PREVIOUS_COMMAND,
    INVALID_ROW_BORDERS,
    NON_FINITE_SOLUTION,
    OBSTACLE_VIOLATION,
    SOLVER_EXCEPTION,
    FallbackKind,
    NmpcConfig,
    NmpcResult,
    VelocityLimits,
)
from vineyard_nav.core.nmpc_plan import Plan, cold_guess, rollout, shifted_plan, young
from vineyard_nav.core.nmpc_problem import (
    PARKED_OBSTACLE,
    build_problem,
    circle_centres,
    fixed_parameters,
    lane_weight_for,
    obstacle_radii,
    reachable_points,
    select_obstacles,
    squared_distances,
)
from vineyard_nav.core.pose import heading_of
from vineyard_nav.core.unicycle import CONTROL_SIZE

# Slack allowed on an obstacle distance before a solution counts as colliding (metres).
OBSTACLE_TOLERANCE = 1e-3
# Share of the obstacle slots per stage a solve cut by its cap retries with: the nearest
# points stay, and the answer is still checked against every point.
DEGRADED_SLOT_SHARE = 0.5
# Prefix of the status of an answer from the reduced retry.
DEGRADED = "degraded"


class NmpcController:
    """The paper's NMPC, built once; call `step` at every control period."""

    def __init__(self, config: NmpcConfig | None = None) -> None:
        self.config = config or NmpcConfig()
        self.config.validate()
        problem = build_problem(self.config)
        self._layout = problem.layout
        self._cold_solver = problem.cold_solver
        self._warm_solver = problem.warm_solver
        self._standstill_solver = problem.standstill_solver
        self.cap_hits = 0  # solves cut by the wall-time or iteration cap
        self.degraded_solves = 0  # of those, answered by the retry with fewer points
        self.reset()
        if self.config.warm_up:
            self._warm_up()
            self.cap_hits = self.degraded_solves = 0

    def _warm_up(self) -> None:
        """Solve once on a typical row so that the first real step is not the slow one."""
        lane = Lane(Line(0.0, 0.6), Line(0.0, -0.6))
        borders = Lane(Line(0.0, 0.9), Line(0.0, -0.9))
        obstacles = np.array([[1.5, 0.3], [2.0, -0.7], [3.0, 0.8]])
        self.step(lane, borders, obstacles)
        self.step(lane, borders, obstacles)
        self.reset()

    # ------------------------------------------------------------------ public API

    def reset(self) -> None:
        """Forget the warm start and the fallback plan (e.g. after another controller drove)."""
        self._plan: Plan | None = None
        self._previous_solution: Plan | None = None
        self._last_command = (0.0, 0.0)
        self._bend = 0.0

    @property
    def last_command(self) -> tuple[float, float]:
        return self._last_command

    def step(
        self,
        lane: Lane,
        row_borders: Lane | None = None,
        obstacles: np.ndarray | None = None,
        previous_command: tuple[float, float] | None = None,
        elapsed: float | None = None,
        limits: VelocityLimits | None = None,
        bend: float = 0.0,
    ) -> NmpcResult:
        """One control step in the current rover frame.

        lane: the (already margin-shifted) lines the cost centres on, chosen by lane mode.
        row_borders: raw row borders for the keep-in constraint, or None to drop it.
        bend: c of the row's curve y = b + a x + c x^2 (curvature / 2), shared by the lane and
        border lines, which are its tangents at x = 0 (0: a straight row).
        obstacles: (M, 2) points, any M. previous_command: the command applied since the
        last step (default: the one returned last); elapsed: for how long (default dt).
        limits: velocity limits for this step (default: the configured ones).
        """
        started = time.perf_counter()
        limits = self.config.limits if limits is None else limits
        problem = self._input_problem(lane, row_borders, obstacles, previous_command, elapsed)
        try:
            bend = float(bend)
        except (TypeError, ValueError):
            bend = math.nan
        if not problem and not math.isfinite(bend):
            problem = INVALID_LANE
        if not isinstance(limits, VelocityLimits) or limits.problem():
            problem = INVALID_LIMITS
            limits = VelocityLimits(0.0, 0.0, 0.0)
        if problem:
            self._plan = None
            return self._finish(self._stop(problem, 0), limits, started)
        applied = self._last_command if previous_command is None else previous_command
        elapsed = self.config.time_step if elapsed is None else float(elapsed)
        given = np.asarray(obstacles if obstacles is not None else [])
        points = reachable_points(self.config, given, limits)
        previous_plan, self._plan = self._plan, None
        try:
            self._plan = shifted_plan(previous_plan, applied, elapsed, self.config)
            result = self._solve(lane, row_borders, points, applied, limits, bend)
        except Exception as error:  # never raise into the control loop
            result = self._fall_back(f"{SOLVER_EXCEPTION}: {error}", 0, points)
        return self._finish(result, limits, started)

    # ------------------------------------------------------------------ one step

    def _input_problem(self, lane, row_borders, obstacles, previous_command, elapsed):
        """Name the first unusable input, or None; such inputs give a stop, never a raise."""
        if not isinstance(lane, Lane) or not lane.is_finite():
            return INVALID_LANE
        if row_borders is not None and (
            not isinstance(row_borders, Lane) or not row_borders.is_finite()
        ):
            return INVALID_ROW_BORDERS
        if obstacles is not None:
            try:
                points = np.asarray(obstacles, dtype=float)
            except (TypeError, ValueError):
                return INVALID_OBSTACLES
            if points.size and (points.ndim != 2 or points.shape[1] != 2):
                return INVALID_OBSTACLES
            if not np.all(np.isfinite(points)):
                return INVALID_OBSTACLES
        if previous_command is not None:
            try:
                values = [float(value) for value in previous_command]
            except (TypeError, ValueError):
                return INVALID_PREVIOUS_COMMAND
            if len(values) != 2 or not all(map(math.isfinite, values)):
                return INVALID_PREVIOUS_COMMAND
        if elapsed is not None:
            try:
                usable = math.isfinite(float(elapsed)) and float(elapsed) >= 0.0
            except (TypeError, ValueError):
                usable = False
            if not usable:
                return INVALID_ELAPSED
        return None

    def _solve(self, lane, row_borders, points, applied, limits, bend: float) -> NmpcResult:
        """Solve from the shifted plan (or a cold guess); re-solve once on a missed point."""
        config = self.config
        warm = self._plan is not None and config.warm_start
        guess = self._plan if warm else self._previous_solution
        if guess is None:
            guess = cold_guess(applied, limits, config, self._layout.constraint_stride)
        radii = obstacle_radii(self.config, points)
        selection = select_obstacles(config, points, radii, guess.states[1:])
        lane_weight = lane_weight_for(config, lane, points, limits, bend)
        fixed = fixed_parameters(lane, row_borders, lane_weight, applied, bend)
        self._bend = bend
        solution, status, success, iterations = self._call_solver(
            guess, fixed, selection, limits, warm
        )
        if success and config.recheck_obstacles and self._violates(solution, points, radii):
            selection = select_obstacles(
                config, points, radii, guess.states[1:], solution.states[1:]
            )
            solution, status, success, more = self._call_solver(
                solution, fixed, selection, limits, True
            )
            iterations += more
            if success and self._violates(solution, points, radii):
                success, status = False, OBSTACLE_VIOLATION
        if not success:
            capped = self._capped_iterate(solution, status, points, radii, row_borders)
            if capped is not None:
                self._plan = capped
                return self._answer(capped, status, iterations, FallbackKind.CAPPED_ITERATE)
            if status in CAPPED_STATUSES:
                return self._degraded(solution, status, iterations, fixed, selection, points,
                                      radii, row_borders, limits)
            return self._fall_back(status, iterations, points, radii)
        self._plan = self._previous_solution = solution
        return self._answer(solution, status, iterations)

    def _degraded(self, iterate: Plan, status: str, iterations: int, fixed, selection,
                  points, radii, row_borders: Lane | None, limits) -> NmpcResult:
        """A solve cut by its cap retried, warm from where it stopped, with the nearest share
        of the obstacle slots only, before the shifted plan or a stop.

        Dense clutter (cover crop) is what makes solves run into the cap; alternating stops
        and replayed plans then made the angular command chatter. The retry's answer counts
        only if it keeps R from every point, selected or not, and stays inside the row.
        """
        self.cap_hits += 1
        reduced = fewer_obstacles(self.config, selection, DEGRADED_SLOT_SHARE)
        solution, retry_status, success, more = self._call_solver(
            iterate if np.all(np.isfinite(iterate.controls)) else self._plan or iterate,
            fixed, reduced, limits, True)
        iterations += more
        if success and not self._violates(solution, points, radii):
            self.degraded_solves += 1
            self._plan = self._previous_solution = solution
            return self._answer(solution, f"{DEGRADED}:{status}", iterations)
        capped = self._capped_iterate(solution, retry_status, points, radii, row_borders)
        if capped is not None:
            self.degraded_solves += 1
            self._plan = capped
            return self._answer(capped, f"{DEGRADED}:{retry_status}", iterations,
                                FallbackKind.CAPPED_ITERATE)
        return self._fall_back(status, iterations, points, radii)

    def _capped_iterate(self, plan: Plan, status: str, points, radii,
                        row_borders: Lane | None) -> Plan | None:
        """The iterate IPOPT stopped at, if its controls really drive a safe trajectory.

        On a busy machine the wall-time cap cuts warm solves that are one or two iterations
        from the optimum; stopping the rover then (or replaying an older plan) is worse
        than using that iterate. Its controls are within the bounds (interior point), but
        its states need not satisfy the dynamics yet: roll the controls out through the
        model and accept only if the rollout keeps R from every point and inside the row.
        """
        if status not in CAPPED_STATUSES or not np.all(np.isfinite(plan.controls)):
            return None
        rolled = replace(plan, states=rollout(plan.controls, self.config.time_step))
        if self._violates(rolled, points, radii):
            return None
        if row_borders is not None and not self._inside_row(rolled.states, row_borders):
            return None
        return rolled

    def _inside_row(self, states: np.ndarray, borders: Lane) -> bool:
        """Every predicted position at least R inside both raw row borders (or not worse
        than where the rover already is, so a rover brushing a border can leave it)."""
        margin, bend = self.config.safety_margin, self._bend
        x, y = states[:, 0], states[:, 1]
        curve, turn = bend * x * x, 2.0 * bend * x
        left = (borders.left.slope * x + borders.left.intercept + curve - y) / np.hypot(
            1.0, borders.left.slope + turn)
        right = (y - borders.right.slope * x - borders.right.intercept - curve) / np.hypot(
            1.0, borders.right.slope + turn)
        need_left = min(margin, float(left[0])) - OBSTACLE_TOLERANCE
        need_right = min(margin, float(right[0])) - OBSTACLE_TOLERANCE
        return bool(np.all(left[1:] >= need_left) and np.all(right[1:] >= need_right))

    def _violates(self, plan: Plan, points: np.ndarray, radii: np.ndarray) -> bool:
        """Whether a plan comes closer than allowed to any point, selected or not."""
        if not len(points) or self.config.obstacles_per_stage == 0:
            return False
        centres = circle_centres(plan.states[1:], self.config.circle_offsets)
        distances = squared_distances(centres, points)
        allowed = np.maximum(np.sqrt(radii) - OBSTACLE_TOLERANCE, 0.0) ** 2
        return bool(np.any(distances < allowed[None, :]))

    def _call_solver(self, guess: Plan, fixed, selection, limits, warm: bool):
        """One solver call from a plan; returns (plan, status, success, iterations)."""
        layout = self._layout
        lower, upper = layout.bounds(limits)
        primal = np.zeros(layout.decision_size)
        primal[layout.state_index] = guess.states
        primal[layout.control_index] = guess.controls
        primal[layout.slack_index] = np.maximum(guess.slacks, 0.0)
        if layout.previous_index is not None:
            primal[layout.previous_index] = np.vstack((fixed[-CONTROL_SIZE:], guess.controls))
        primal = np.clip(primal, lower, upper)
        arguments = {
            "x0": primal,
            "p": np.concatenate((fixed, selection)),
            "lbx": lower,
            "ubx": upper,
            "lbg": layout.lower_constraints,
            "ubg": layout.upper_constraints,
        }
        if warm:
            solver = self._warm_solver
        elif max(abs(value) for value in self._last_command) < 1e-3:
            solver = self._standstill_solver  # at rest: no hurry, and cold solves are slow
        else:
            solver = self._cold_solver
        if warm:
            bound_duals = np.zeros(layout.decision_size)
            bound_duals[layout.state_index] = guess.state_duals
            bound_duals[layout.control_index] = guess.control_duals
            bound_duals[layout.slack_index] = guess.slack_duals
            constraint_duals = np.zeros(layout.lower_constraints.size)
            constraint_duals[layout.constraint_index] = guess.constraint_duals
            arguments["lam_x0"] = bound_duals
            arguments["lam_g0"] = constraint_duals
        output = solver(**arguments)
        stats = solver.stats()
        plan = self._plan_from(output)
        finite = all(
            np.all(np.isfinite(part))
            for part in (plan.states, plan.controls, plan.constraint_duals)
        )
        status = str(stats.get("return_status", "unknown"))
        if self.config.solver == "fatrop":
            # FATROP reports a bare return flag; prefix casadi's unified status to name it.
            status = f"{stats.get('unified_return_status', 'fatrop')}:{status}"
        success = bool(stats.get("success", False)) and finite
        return plan, status if finite else NON_FINITE_SOLUTION, success, int(
            stats.get("iter_count", 0)
        )

    def _plan_from(self, output: dict) -> Plan:
        layout = self._layout
        primal = np.asarray(output["x"]).ravel()
        bound_duals = np.asarray(output["lam_x"]).ravel()
        constraint_duals = np.asarray(output["lam_g"]).ravel()
        return Plan(
            states=primal[layout.state_index],
            controls=primal[layout.control_index],
            slacks=primal[layout.slack_index],
            state_duals=bound_duals[layout.state_index],
            control_duals=bound_duals[layout.control_index],
            slack_duals=bound_duals[layout.slack_index],
            constraint_duals=constraint_duals[layout.constraint_index],
        )

    # ------------------------------------------------------------------ answers

    def _answer(self, plan: Plan, status: str, iterations: int,
                fallback: FallbackKind = FallbackKind.NONE) -> NmpcResult:
        """The plan's first control; a fallback answer is never a success."""
        linear, angular = (float(value) for value in plan.controls[0])
        return NmpcResult(
            command=(linear, angular),
            trajectory=self._trajectory(plan.states),
            status=status,
            success=fallback is FallbackKind.NONE,
            iterations=iterations,
            solve_time=0.0,
            fallback=fallback,
        )

    def _fall_back(self, status, iterations, points, radii=None) -> NmpcResult:
        """The shifted previous plan while it is young and collision-free, else a stop."""
        plan = self._plan
        if radii is None:
            radii = obstacle_radii(self.config, points)
        usable = (
            plan is not None
            and young(plan, self.config)
            and not self._violates(plan, points, radii)
        )
        if not usable:
            self._plan = None
            return self._stop(status, iterations)
        return self._answer(plan, status, iterations, FallbackKind.SHIFTED_PLAN)

    def _stop(self, status: str, iterations: int) -> NmpcResult:
        trajectory = np.zeros((self.config.horizon + 1, 3))
        return NmpcResult(
            command=(0.0, 0.0),
            trajectory=trajectory,
            status=status,
            success=False,
            iterations=iterations,
            solve_time=0.0,
            fallback=FallbackKind.STOP,
        )

    @staticmethod
    def _trajectory(states: np.ndarray) -> np.ndarray:
        return np.column_stack((states[:, 0], states[:, 1], heading_of(states[:, 2:4])))

    def _finish(self, result: NmpcResult, limits: VelocityLimits, started: float) -> NmpcResult:
        """Last line of defence: a finite command within the limits, whatever came before."""
        linear, angular = result.command
        if not (math.isfinite(linear) and math.isfinite(angular)):
            self._plan = None
            result = self._stop(NON_FINITE_SOLUTION, result.iterations)
            linear, angular = result.command
        command = limits.clip(linear, angular)
        self._last_command = command
        return replace(result, command=command, solve_time=time.perf_counter() - started)


def fewer_obstacles(config: NmpcConfig, selection: np.ndarray, share: float) -> np.ndarray:
    """The obstacle parameters with only the nearest `share` of each stage's slots kept
    (slots are ordered nearest first); the others are parked far behind the rover."""
    slots = config.obstacles_per_stage
    if slots == 0:
        return selection
    keep = max(1, int(slots * share))
    parameters = np.array(selection, dtype=float).reshape(config.horizon, slots, 3)
    parameters[:, keep:, 0:2] = PARKED_OBSTACLE
    parameters[:, keep:, 2] = config.obstacle_radius**2
    return parameters.ravel()

