"""Position-agnostic NMPC of the paper: follow the lane seen by the camera, avoid obstacle points.

Every solve lives in the CURRENT rover frame (x forward, y left), rover at the origin heading
along x; nothing is localised. The NLP is built once (multiple shooting, RK4, SX graph) and all
per-step data enter as parameters or bounds, so a step is one warm-started IPOPT call (or
FATROP, behind a config switch) plus a little numpy. Whatever happens inside, `step` returns
a finite command within the current limits: the optimum, the shifted previous plan for a few
steps, or a stop.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from enum import StrEnum

import casadi as ca
import numpy as np

from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.core.pose import (
    ORIGIN_POSE,
    clamp,
    half_angle_state,
    heading_of,
    integrate_pose,
    pose_of_state,
    rotate_half_angle,
    to_frame,
)
from vineyard_nav.core.unicycle import CONTROL_SIZE, ORIGIN_STATE, STATE_SIZE, discrete_model

# Unused obstacle slots sit this far behind the rover: out of reach of any plan, yet close
# enough that their constraint gradients (2 * distance) do not distort IPOPT's scaling.
PARKED_OBSTACLE = (-50.0, 0.0)
# Stand-in borders when the caller gives none: the keep-in constraint is then inactive.
PARKED_BORDERS = Lane(Line(0.0, 1.0e3), Line(0.0, -1.0e3))
# A raw IPOPT failure keeps its own status string; these name the problems we detect first.
INVALID_LANE = "invalid_lane"
INVALID_ROW_BORDERS = "invalid_row_borders"
INVALID_OBSTACLES = "invalid_obstacles"
INVALID_PREVIOUS_COMMAND = "invalid_previous_command"
INVALID_LIMITS = "invalid_limits"
INVALID_ELAPSED = "invalid_elapsed"
SOLVER_EXCEPTION = "solver_exception"
NON_FINITE_SOLUTION = "non_finite_solution"
OBSTACLE_VIOLATION = "obstacle_violation"
ORIGIN_STATE_ROW = np.array([ORIGIN_STATE], dtype=float)
# Slack allowed on an obstacle distance before a solution counts as colliding (metres).
OBSTACLE_TOLERANCE = 1e-3


class FallbackKind(StrEnum):
    """Which answer `step` gave instead of a fresh optimum, if any."""

    NONE = "none"
    CAPPED_ITERATE = "capped_iterate"
    SHIFTED_PLAN = "shifted_plan"
    STOP = "stop"


# IPOPT stopped early; its last iterate may still be a usable plan (checked by rollout).
CAPPED_STATUSES = ("Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded",
                   "Maximum_Iterations_Exceeded")


@dataclass(frozen=True, slots=True)
class VelocityLimits:
    """Input saturation of the paper (v_min <= v <= v_max, |omega| <= omega_max).

    v_min <= 0 <= v_max is required so that a stop is always a command within the limits.
    """

    linear_min: float = 0.0
    linear_max: float = 0.5
    angular_max: float = 0.5

    def problem(self) -> str | None:
        """Why these limits are unusable, or None."""
        values = (self.linear_min, self.linear_max, self.angular_max)
        if not all(isinstance(value, int | float) and math.isfinite(value) for value in values):
            return "limits must be finite numbers"
        if not self.linear_min <= 0.0 <= self.linear_max:
            return "limits need linear_min <= 0 <= linear_max so a stop is allowed"
        if self.angular_max < 0.0:
            return "angular_max must be >= 0"
        return None

    def clip(self, linear: float, angular: float) -> tuple[float, float]:
        return (clamp(linear, self.linear_min, self.linear_max),
                clamp(angular, -self.angular_max, self.angular_max))

    @property
    def linear_reach(self) -> float:
        return max(abs(self.linear_min), abs(self.linear_max))


@dataclass(frozen=True, slots=True)
class NmpcConfig:
    """Horizon, weights and solver settings; the defaults are the measured fast setup.

    N = 20 steps of 0.1 s: a 2 s (1 m at 0.5 m/s) look-ahead, well inside the 0.4-6 m the
    camera sees, at the 10 Hz the Clearpath base wants; see the bench for N = 10 / 30.
    """

    horizon: int = 20
    time_step: float = 0.1
    rk4_substeps: int = 1
    limits: VelocityLimits = field(default_factory=VelocityLimits)
    # R of the paper: obstacle clearance and inward shift of the row borders (Jackal: 0.3 m).
    safety_margin: float = 0.3
    # Clearance from obstacle points [m], at least safety_margin (the paper uses R). R is
    # measured from base_link, but a Jackal's corner is 0.333 m out (a Husky's 0.598 m):
    # set this to the footprint's half-diagonal plus a margin so a corner cannot touch.
    obstacle_clearance: float = 0.0
    # The footprint as this many equal circles of radius obstacle_radius, centred along
    # the rover's x axis over footprint_length [m] (1 circle: a disk at base_link, the
    # paper's constraint). A disk must reach the corners, so beside the rover it keeps
    # far more room than the body needs: with one 0.36 m disk a Jackal (0.43 m wide) needs
    # a 0.72 m gap, with two 0.3 m circles 0.60 m, which is what lets it pass a box in a
    # 1.5 m row. Centres lie at -L/2 + L/(2n) + i L/n, so with n circles of radius
    # sqrt((L/2n)^2 + (W/2)^2) the rectangle L x W is covered.
    footprint_circles: int = 1
    footprint_length: float = 0.0
    lane_weight: float = 1.0
    # K_lane while an obstacle point intrudes on the lane (see lane_weight_for): 0.2 let
    # the lock-step obstacle_in_row pass a box and a post in a 1.5 m row that K_lane = 1
    # parked in front of; rows without obstacles never use it.
    obstacle_lane_weight: float = 0.2
    alignment_weight: float = 1.0
    # Above ~5 the rover no longer parks in front of a point on the centre line (a local
    # optimum where travel and lane centring balance); above ~20 it cuts curves.
    travel_weight: float = 10.0
    linear_change_weight: float = 1.0
    # 80 rather than 10: in lock-step (python -m vineyard_nav.tools.lockstep --seeds 2
    # --set angular_change_weight=W) omega_std fell from 0.024-0.027 / 0.033-0.035 rad/s
    # (straight / curved) at W = 40 to 0.021-0.022 / 0.028-0.033 at 80, MAE no worse. 160
    # smoothed more (0.018-0.020 / 0.026-0.028) but corrects slowly: 8.2 s instead of 6.8 s
    # from a 0.3 m offset to within 2 cm, and on a 20 m radius arc it settles 6 cm off the
    # lane centre instead of 4 (test_nmpc's corridors).
    angular_change_weight: float = 80.0
    # Exact (L1) penalty on the keep-in slack: larger than any multiplier, so it stays zero
    # whenever the hard constraint would be feasible.
    keep_in_row_penalty: float = 200.0
    minimum_lane_width: float = 0.1
    # Obstacle points constrained per stage: the nearest to the warm-start trajectory.
    obstacles_per_stage: int = 6
    # False: every point at every stage (the naive setup; needs obstacles_per_stage >= M).
    select_obstacles: bool = True
    obstacle_reach_margin: float = 0.5
    # Re-solve once when the optimum violates a point that was not selected.
    recheck_obstacles: bool = True
    max_iterations: int = 60
    # Half the 0.1 s control period; IPOPT only (FATROP has no wall-time option, only the
    # iteration cap). A capped solve answers with the shifted plan.
    max_wall_time: float = 0.05
    # IPOPT's scaled KKT tolerance: 1e-4 saves one of ~3 warm iterations (about 1 ms here)
    # and is far below what a 0.5 m/s rover can act on.
    tolerance: float = 1e-4
    # IPOPT also stops at the first iterate within 10 x tolerance ("acceptable") whose
    # constraints hold to acceptable_constraint_violation: most warm solves then take one
    # iteration, not two (the second mainly shrank the barrier parameter): in the bench
    # (N = 20, M = 100) 99 of 115 warm steps took one iteration instead of 2-4, and the
    # median step fell from ~4.9 to ~3.9 ms. IPOPT's own default (15 iterations, 1e-2
    # violation) would let a centimetre-deep obstacle violation count as acceptable.
    acceptable_iterations: int = 1
    acceptable_constraint_violation: float = 1e-4
    # True: shifted primal AND dual start with IPOPT's warm-start options. False: IPOPT's
    # default start from the previous solution as it stands (not shifted), as do-mpc does.
    warm_start: bool = True
    # The barrier parameter the warm start resumes at. With one acceptable iteration the
    # answer keeps this much complementarity: 1e-5 put the bench's closed-loop path within
    # 1.2 mm of the fully converged one (1e-4: 3.5 mm), for the same iteration counts.
    warm_start_mu: float = 1e-5
    symbolic: str = "sx"
    expand: bool = True
    # "ipopt" (default) or "fatrop" (structure-exploiting, same formulation re-laid out).
    solver: str = "ipopt"
    # Wall-time cap of a cold solve while the rover stands still (after a stop, or at the
    # start): nothing is lost by thinking longer, and from a stop in front of an obstacle a
    # cold solve needs tens of iterations that a loaded machine does not finish in 50 ms,
    # so each capped solve would stop it again, for good.
    standstill_wall_time: float = 0.25
    # Steps the shifted previous plan may stand in for failed solves before a stop.
    fallback_plan_steps: int = 5
    warm_up: bool = True

    @property
    def obstacle_radius(self) -> float:
        return max(self.obstacle_clearance, self.safety_margin)

    @property
    def circle_offsets(self) -> tuple[float, ...]:
        """x of each footprint circle's centre in the rover frame [m]."""
        count, length = self.footprint_circles, self.footprint_length
        return tuple(-0.5 * length + length * (index + 0.5) / count for index in range(count))

    def validate(self) -> None:
        """Raise ValueError on a configuration that cannot give a well-posed NLP."""
        checks = [
            (self.horizon >= 2, "horizon must be >= 2"),
            (self.time_step > 0.0, "time_step must be > 0"),
            (self.rk4_substeps >= 1, "rk4_substeps must be >= 1"),
            (self.safety_margin >= 0.0, "safety_margin must be >= 0"),
            (self.obstacle_clearance >= 0.0, "obstacle_clearance must be >= 0"),
            (self.minimum_lane_width > 0.0, "minimum_lane_width must be > 0"),
            (self.obstacles_per_stage >= 0, "obstacles_per_stage must be >= 0"),
            (1 <= self.footprint_circles <= 5, "footprint_circles must be within [1, 5]"),
            (self.footprint_length >= 0.0, "footprint_length must be >= 0"),
            (self.max_iterations >= 1, "max_iterations must be >= 1"),
            (self.tolerance > 0.0, "tolerance must be > 0"),
            (self.acceptable_iterations >= 0, "acceptable_iterations must be >= 0"),
            (self.acceptable_constraint_violation > 0.0,
             "acceptable_constraint_violation must be > 0"),
            (self.max_wall_time > 0.0, "max_wall_time must be > 0"),
            (self.standstill_wall_time > 0.0, "standstill_wall_time must be > 0"),
            (self.fallback_plan_steps >= 0, "fallback_plan_steps must be >= 0"),
            (self.symbolic in ("sx", "mx"), "symbolic must be 'sx' or 'mx'"),
            (self.solver in ("ipopt", "fatrop"), "solver must be 'ipopt' or 'fatrop'"),
            (self.keep_in_row_penalty > 0.0, "keep_in_row_penalty must be > 0"),
        ]
        weights = (
            self.lane_weight,
            self.obstacle_lane_weight,
            self.alignment_weight,
            self.travel_weight,
            self.linear_change_weight,
            self.angular_change_weight,
        )
        checks.append((all(w >= 0.0 for w in weights), "weights must be >= 0"))
        for passed, message in checks:
            if not passed:
                raise ValueError(message)
        problem = self.limits.problem()
        if problem:
            raise ValueError(problem)


def naive_config(obstacle_count: int, **overrides) -> NmpcConfig:
    """The same formulation set up the do-mpc way: MX, no expand, cold, all points everywhere."""
    settings = dict(
        symbolic="mx",
        expand=False,
        warm_start=False,
        select_obstacles=False,
        recheck_obstacles=False,
        obstacles_per_stage=obstacle_count,
        max_wall_time=10.0,
        max_iterations=200,
        acceptable_iterations=15,  # IPOPT's default, which do-mpc leaves alone
    )
    settings.update(overrides)
    return NmpcConfig(**settings)


@dataclass(frozen=True, slots=True)
class NmpcResult:
    """One control step: the command to apply and how it was obtained."""

    command: tuple[float, float]
    # (N + 1, 3): x, y, theta of the plan in the rover frame of this step.
    trajectory: np.ndarray
    status: str
    success: bool
    iterations: int
    solve_time: float
    fallback: FallbackKind = FallbackKind.NONE

    @property
    def used_fallback(self) -> bool:
        return self.fallback is not FallbackKind.NONE


@dataclass(slots=True)
class _Plan:
    """A primal-dual iterate in the rover frame of one step, ready to warm start the next."""

    states: np.ndarray  # (N + 1, 4)
    controls: np.ndarray  # (N, 2)
    slacks: np.ndarray  # (N,)
    state_duals: np.ndarray  # (N + 1, 4) bound multipliers
    control_duals: np.ndarray  # (N, 2)
    slack_duals: np.ndarray  # (N,)
    constraint_duals: np.ndarray  # (N, stride of one stage's constraints)
    # Steps since this plan was an optimum (0: fresh).
    age: int = 0


class NmpcController:
    """The paper's NMPC, built once; call `step` at every control period."""

    def __init__(self, config: NmpcConfig | None = None) -> None:
        self.config = config or NmpcConfig()
        self.config.validate()
        self._build()
        self.reset()
        if self.config.warm_up:
            self._warm_up()

    # ------------------------------------------------------------------ construction

    def _build(self) -> None:
        """Build the NLP and its solvers once; per-step data enter as parameters and bounds."""
        config = self.config
        horizon, slots = config.horizon, config.obstacles_per_stage
        symbol = ca.SX if config.symbolic == "sx" else ca.MX
        pieces = self._stage_functions()
        lane = symbol.sym("lane", 4)
        borders = symbol.sym("borders", 4)
        lane_weight = symbol.sym("lane_weight")
        previous = symbol.sym("u_prev", CONTROL_SIZE)
        obstacles = symbol.sym("obstacles", 3 * slots * horizon)
        per_stage = [obstacles[3 * slots * k : 3 * slots * (k + 1)] for k in range(horizon)]
        parameters = (lane, borders, lane_weight, previous, per_stage)
        if config.solver == "fatrop":
            nlp, equality = self._fatrop_nlp(symbol, pieces, parameters)
        else:
            nlp, equality = self._ipopt_nlp(symbol, pieces, parameters)
        # Order matters: _call_solver reads the previous command as the tail of the fixed part.
        nlp["p"] = ca.vertcat(lane, borders, lane_weight, previous, obstacles)
        self._lower_constraints = np.zeros(equality.size)
        self._upper_constraints = np.where(equality, 0.0, np.inf)
        if config.solver == "fatrop":
            self._cold_solver = self._warm_solver = ca.nlpsol(
                "nmpc_fatrop", "fatrop", nlp, self._fatrop_options(equality)
            )
            self._standstill_solver = self._cold_solver
            return
        self._cold_solver = ca.nlpsol("nmpc_cold", "ipopt", nlp, self._solver_options(False))
        self._standstill_solver = (
            ca.nlpsol("nmpc_standstill", "ipopt", nlp,
                      self._solver_options(False, config.standstill_wall_time))
            if config.standstill_wall_time > config.max_wall_time
            else self._cold_solver
        )
        self._warm_solver = (
            ca.nlpsol("nmpc_warm", "ipopt", nlp, self._solver_options(True))
            if config.warm_start
            else self._cold_solver
        )

    @property
    def _obstacle_rows(self) -> int:
        """Obstacle constraints per stage: each selected point against each circle."""
        return self.config.obstacles_per_stage * self.config.footprint_circles

    def _ipopt_nlp(self, symbol, pieces, parameters) -> tuple[dict, np.ndarray]:
        """Stage-interleaved multiple shooting: [x_k, u_k, s_k+1] ... x_N.

        Constraint block k: x_k+1 - F(x_k, u_k), then the obstacle and keep-in constraints
        of x_k+1, so that block k of the duals shifts as one piece.
        """
        tracking, smoothing, stage_constraints, model, travel = pieces
        lane, borders, lane_weight, previous, obstacles = parameters
        horizon = self.config.horizon
        states = [symbol.sym(f"x_{k}", STATE_SIZE) for k in range(horizon + 1)]
        controls = [symbol.sym(f"u_{k}", CONTROL_SIZE) for k in range(horizon)]
        slacks = [symbol.sym(f"s_{k + 1}") for k in range(horizon)]
        cost = travel(states[horizon], lane)
        blocks, decision = [], []
        for k in range(horizon):
            before = previous if k == 0 else controls[k - 1]
            cost += tracking(states[k + 1], lane, lane_weight)
            cost += smoothing(controls[k], before, slacks[k])
            blocks.append(states[k + 1] - model(states[k], controls[k]))
            blocks.append(stage_constraints(states[k + 1], slacks[k], obstacles[k], borders))
            decision += [states[k], controls[k], slacks[k]]
        decision.append(states[horizon])
        stride = STATE_SIZE + CONTROL_SIZE + 1
        starts = stride * np.arange(horizon + 1)
        self._state_index = starts[:, None] + np.arange(STATE_SIZE)
        self._control_index = starts[:-1, None] + STATE_SIZE + np.arange(CONTROL_SIZE)
        self._slack_index = starts[:-1] + STATE_SIZE + CONTROL_SIZE
        self._previous_index = None
        self._decision_size = stride * horizon + STATE_SIZE
        self._constraint_stride = STATE_SIZE + self._obstacle_rows + 2
        self._constraint_index = np.arange(horizon * self._constraint_stride).reshape(
            horizon, self._constraint_stride
        )
        equality = np.zeros(self._constraint_index.size, dtype=bool)
        equality[self._constraint_index[:, :STATE_SIZE].ravel()] = True
        nlp = {"x": ca.vertcat(*decision), "f": cost, "g": ca.vertcat(*blocks)}
        return nlp, equality

    def _fatrop_nlp(self, symbol, pieces, parameters) -> tuple[dict, np.ndarray]:
        """The optimal-control layout FATROP's structure detection needs.

        The state carries the previous command (p_k = u_k-1) so the r-term is stage-local;
        the slack s_k+1 is a control of stage k; the initial state is an equality constraint;
        obstacle and keep-in constraints of x_k+1 are written on F(x_k, u_k), so that every
        constraint belongs to one stage.
        """
        tracking, smoothing, stage_constraints, model, travel = pieces
        lane, borders, lane_weight, previous, obstacles = parameters
        horizon = self.config.horizon
        states = [symbol.sym(f"x_{k}", STATE_SIZE) for k in range(horizon + 1)]
        befores = [symbol.sym(f"p_{k}", CONTROL_SIZE) for k in range(horizon + 1)]
        controls = [symbol.sym(f"u_{k}", CONTROL_SIZE) for k in range(horizon)]
        slacks = [symbol.sym(f"s_{k + 1}") for k in range(horizon)]
        cost = travel(states[horizon], lane)
        blocks, decision, equality, index = [], [], [], []
        count = 0
        for k in range(horizon):
            following = model(states[k], controls[k])
            cost += tracking(states[k + 1], lane, lane_weight)
            cost += smoothing(controls[k], befores[k], slacks[k])
            blocks += [states[k + 1] - following, befores[k + 1] - controls[k]]
            dynamics = list(range(count, count + STATE_SIZE))
            equality += [True] * (STATE_SIZE + CONTROL_SIZE)
            count += STATE_SIZE + CONTROL_SIZE
            if k == 0:
                blocks += [states[0] - ca.DM(ORIGIN_STATE), befores[0] - previous]
                equality += [True] * (STATE_SIZE + CONTROL_SIZE)
                count += STATE_SIZE + CONTROL_SIZE
            blocks.append(stage_constraints(following, slacks[k], obstacles[k], borders))
            rows = self._obstacle_rows + 2
            equality += [False] * rows
            index.append(dynamics + list(range(count, count + rows)))
            count += rows
            decision += [states[k], befores[k], controls[k], slacks[k]]
        decision += [states[horizon], befores[horizon]]
        stride = STATE_SIZE + 2 * CONTROL_SIZE + 1
        starts = stride * np.arange(horizon + 1)
        self._state_index = starts[:, None] + np.arange(STATE_SIZE)
        self._previous_index = starts[:, None] + STATE_SIZE + np.arange(CONTROL_SIZE)
        self._control_index = starts[:-1, None] + STATE_SIZE + CONTROL_SIZE + np.arange(2)
        self._slack_index = starts[:-1] + STATE_SIZE + 2 * CONTROL_SIZE
        self._decision_size = stride * horizon + STATE_SIZE + CONTROL_SIZE
        self._constraint_stride = STATE_SIZE + self._obstacle_rows + 2
        self._constraint_index = np.array(index)
        nlp = {"x": ca.vertcat(*decision), "f": cost, "g": ca.vertcat(*blocks)}
        return nlp, np.array(equality)

    def _fatrop_options(self, equality: np.ndarray) -> dict:
        config = self.config
        return {
            "structure_detection": "auto",
            "equality": [bool(flag) for flag in equality],
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "fatrop": {
                "print_level": 0,
                "max_iter": config.max_iterations,
                "tol": config.tolerance,
                # FATROP rejects warm_start_init_point; a small initial barrier on the shifted
                # primal start is what makes its warm start.
                "mu_init": config.warm_start_mu if config.warm_start else 0.1,
            },
        }

    def _stage_functions(self) -> tuple[ca.Function, ...]:
        """Cost and constraint pieces as SX functions, shared by every NLP layout.

        Our SX graphs inline them; the naive MX graph calls them per stage, as do-mpc does
        with its model, cost and constraint functions.
        """
        config, slots = self.config, self.config.obstacles_per_stage
        state = ca.SX.sym("x", STATE_SIZE)
        control = ca.SX.sym("u", CONTROL_SIZE)
        before = ca.SX.sym("u_before", CONTROL_SIZE)
        slack = ca.SX.sym("s")
        lane = ca.SX.sym("lane", 4)
        borders = ca.SX.sym("borders", 4)
        obstacles = ca.SX.sym("obstacles", 3 * slots)
        lane_weight = ca.SX.sym("lane_weight")

        change = control - before
        tracking = lane_weight * self._lane_cost(
            state, lane
        ) + config.alignment_weight * self._alignment_cost(state, lane)
        smoothing = (
            config.linear_change_weight * change[0] ** 2
            + config.angular_change_weight * change[1] ** 2
            + config.keep_in_row_penalty * slack
        )
        cosine = state[2] ** 2 - state[3] ** 2
        sine = 2.0 * state[2] * state[3]
        centres = [state[0:2] + offset * ca.vertcat(cosine, sine) if offset else state[0:2]
                   for offset in config.circle_offsets]
        clearances = [
            ca.sumsqr(centre - obstacles[3 * slot : 3 * slot + 2]) - obstacles[3 * slot + 2]
            for slot in range(slots)
            for centre in centres
        ]
        constraints = ca.vertcat(*clearances, self._keep_in_margins(state, borders) + slack)
        travel = -config.travel_weight * self._travel(state, lane)
        return (
            ca.Function("tracking", [state, lane, lane_weight], [tracking]),
            ca.Function("smoothing", [control, before, slack], [smoothing]),
            ca.Function("stage_constraints", [state, slack, obstacles, borders], [constraints]),
            discrete_model(config.time_step, config.rk4_substeps),
            ca.Function("travel", [state, lane], [travel]),
        )

    def _solver_options(self, warm: bool, wall_time: float | None = None) -> dict:
        config = self.config
        ipopt = {
            "print_level": 0,
            "sb": "yes",
            "max_iter": config.max_iterations,
            "max_wall_time": wall_time or config.max_wall_time,
            "tol": config.tolerance,
            "acceptable_tol": 10.0 * config.tolerance,
            "acceptable_iter": config.acceptable_iterations,
            "acceptable_constr_viol_tol": config.acceptable_constraint_violation,
            "linear_solver": "mumps",
        }
        if warm:
            # Trust the shifted primal-dual point: start near the end of the barrier path
            # and push it only minimally off its bounds.
            ipopt.update(
                {
                    "warm_start_init_point": "yes",
                    "mu_init": config.warm_start_mu,
                    "warm_start_bound_push": 1e-6,
                    "warm_start_bound_frac": 1e-6,
                    "warm_start_slack_bound_push": 1e-6,
                    "warm_start_slack_bound_frac": 1e-6,
                    "warm_start_mult_bound_push": 1e-6,
                }
            )
        return {
            "ipopt": ipopt,
            "print_time": False,
            "expand": config.expand,
            "error_on_fail": False,
        }

    @staticmethod
    def _lane_edges(state, lane):
        """Lane lines evaluated at the stage's depth x1: (y_left, y_right)."""
        return lane[0] * state[0] + lane[1], lane[2] * state[0] + lane[3]

    def _lane_cost(self, state, lane):
        """The paper's C_lane: 0 on the lane centre, 1 on either lane line.

        Its expanded form equals ((2 y - (y_l + y_r)) / (y_l - y_r))^2; the width gets a floor
        so that lines that cross ahead of the rover never make it singular.
        """
        left, right = self._lane_edges(state, lane)
        width = ca.fmax(left - right, self.config.minimum_lane_width)
        return ((2.0 * state[1] - left - right) / width) ** 2

    @staticmethod
    def _alignment_cost(state, lane):
        """C_align = 2 (1 - cos(theta - atan(a_avg))), zero when aligned with the middle line.

        The paper's (a_avg - tan theta)^2 divides by cos theta: it is singular at 90 deg
        (where the fallback is needed most) and has a second minimum a half-turn away, facing
        backwards. This form is smooth for every heading with a single minimum at alignment;
        near it, it is (theta - atan a_avg)^2, which is the paper's term to second order for a
        row straight ahead (and that term divided by (1 + a_avg^2)^2 otherwise).
        cos theta = x3^2 - x4^2 and sin theta = 2 x3 x4, so no trigonometry enters the graph.
        """
        slope = 0.5 * (lane[0] + lane[2])
        cosine = state[2] ** 2 - state[3] ** 2
        sine = 2.0 * state[2] * state[3]
        return 2.0 * (1.0 - (cosine + slope * sine) / ca.sqrt(1.0 + slope**2))

    @staticmethod
    def _travel(state, lane):
        """Distance travelled along the middle line (the Meyer term, to be maximised)."""
        slope = 0.5 * (lane[0] + lane[2])
        return (state[0] + slope * state[1]) / ca.sqrt(1.0 + slope**2)

    def _keep_in_margins(self, state, borders):
        """Signed clearances to the row borders shifted inward by R (>= 0 means inside)."""
        margin = self.config.safety_margin
        left = (borders[0] * state[0] + borders[1] - state[1]) / ca.sqrt(1.0 + borders[0] ** 2)
        right = (state[1] - borders[2] * state[0] - borders[3]) / ca.sqrt(1.0 + borders[2] ** 2)
        return ca.vertcat(left - margin, right - margin)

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
        self._plan: _Plan | None = None
        self._previous_solution: _Plan | None = None
        self._last_command = (0.0, 0.0)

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
    ) -> NmpcResult:
        """One control step in the current rover frame.

        lane: the (already margin-shifted) lines the cost centres on, chosen by lane mode.
        row_borders: raw row borders for the keep-in constraint, or None to drop it.
        obstacles: (M, 2) points, any M. previous_command: the command applied since the
        last step (default: the one returned last); elapsed: for how long (default dt).
        limits: velocity limits for this step (default: the configured ones).
        """
        started = time.perf_counter()
        limits = self.config.limits if limits is None else limits
        problem = self._input_problem(lane, row_borders, obstacles, previous_command, elapsed)
        if not isinstance(limits, VelocityLimits) or limits.problem():
            problem = INVALID_LIMITS
            limits = VelocityLimits(0.0, 0.0, 0.0)
        if problem:
            self._plan = None
            return self._finish(self._stop(problem, 0), limits, started)
        applied = self._last_command if previous_command is None else previous_command
        elapsed = self.config.time_step if elapsed is None else float(elapsed)
        points = self._reachable(np.asarray(obstacles if obstacles is not None else []), limits)
        previous_plan, self._plan = self._plan, None
        try:
            self._plan = self._shifted_plan(previous_plan, applied, elapsed)
            result = self._solve(lane, row_borders, points, applied, limits)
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

    def _reachable(self, points: np.ndarray, limits: VelocityLimits) -> np.ndarray:
        """Drop points no plan can come within R of (only in our selective setup)."""
        points = points.reshape(-1, 2).astype(float)
        if not self.config.select_obstacles or not len(points):
            return points
        reach = self._reach(limits)
        return points[np.einsum("ij,ij->i", points, points) <= reach**2]

    def _reach(self, limits: VelocityLimits) -> float:
        """How far from base_link a point can matter to any plan of this horizon [m]."""
        config = self.config
        return (
            limits.linear_reach * config.horizon * config.time_step
            + config.obstacle_radius
            + max(abs(offset) for offset in config.circle_offsets)
            + config.obstacle_reach_margin
        )

    def _solve(self, lane, row_borders, points, applied, limits) -> NmpcResult:
        """Solve from the shifted plan (or a cold guess); re-solve once on a missed point."""
        config = self.config
        warm = self._plan is not None and config.warm_start
        guess = self._plan if warm else self._previous_solution
        if guess is None:
            guess = self._cold_guess(applied, limits)
        radii = self._obstacle_radii(points)
        selection = self._select_obstacles(points, radii, guess.states[1:])
        lane_weight = self.lane_weight_for(lane, points, limits)
        fixed = np.concatenate(
            [*self._line_parameters(lane, row_borders), [lane_weight],
             np.asarray(applied, dtype=float)]
        )
        solution, status, success, iterations = self._call_solver(
            guess, fixed, selection, limits, warm
        )
        if success and config.recheck_obstacles and self._violates(solution, points, radii):
            selection = self._select_obstacles(
                points, radii, guess.states[1:], solution.states[1:]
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
            return self._fall_back(status, iterations, points, radii)
        self._plan = self._previous_solution = solution
        return self._answer(solution, status, iterations)

    def lane_weight_for(self, lane: Lane, points: np.ndarray,
                        limits: VelocityLimits | None = None) -> float:
        """K_lane for this step: obstacle_lane_weight while a point intrudes on the lane.

        The centrality paraboloid charges a detour at every stage of the horizon, the travel
        term rewards it only once: with K_lane = 1 a rover facing a box that leaves room to
        pass on one side prefers to park in front of it (a local optimum it never leaves).
        While something stands in the lane (within the obstacle radius of it, ahead of the
        rear footprint circle) centrality yields, and the keep-in-row constraint still holds
        the rover R inside the row.
        """
        config = self.config
        if not len(points) or config.obstacle_lane_weight >= config.lane_weight:
            return config.lane_weight
        x, y = points[:, 0], points[:, 1]
        reach = config.obstacle_radius
        horizon_reach = self._reach(limits or config.limits)  # whatever the selection
        ahead = (x > min(config.circle_offsets) - reach) & (x * x + y * y <= horizon_reach**2)
        inside = (y < lane.left.slope * x + lane.left.intercept + reach) & (
            y > lane.right.slope * x + lane.right.intercept - reach)
        if np.any(ahead & inside):
            return config.obstacle_lane_weight
        return config.lane_weight

    def _capped_iterate(self, plan: _Plan, status: str, points, radii,
                        row_borders: Lane | None) -> _Plan | None:
        """The iterate IPOPT stopped at, if its controls really drive a safe trajectory.

        On a busy machine the wall-time cap cuts warm solves that are one or two iterations
        from the optimum; stopping the rover then (or replaying an older plan) is worse
        than using that iterate. Its controls are within the bounds (interior point), but
        its states need not satisfy the dynamics yet: roll the controls out through the
        model and accept only if the rollout keeps R from every point and inside the row.
        """
        if status not in CAPPED_STATUSES or not np.all(np.isfinite(plan.controls)):
            return None
        dt = self.config.time_step
        pose = ORIGIN_POSE
        states = [ORIGIN_STATE]
        for linear, angular in plan.controls:
            pose = integrate_pose(pose, float(linear), float(angular), dt)
            states.append(half_angle_state(pose))
        rolled = replace(plan, states=np.array(states, dtype=float))
        if self._violates(rolled, points, radii):
            return None
        if row_borders is not None and not self._inside_row(rolled.states, row_borders):
            return None
        return rolled

    def _inside_row(self, states: np.ndarray, borders: Lane) -> bool:
        """Every predicted position at least R inside both raw row borders (or not worse
        than where the rover already is, so a rover brushing a border can leave it)."""
        margin = self.config.safety_margin
        x, y = states[:, 0], states[:, 1]
        left = (borders.left.slope * x + borders.left.intercept - y) / math.hypot(
            1.0, borders.left.slope)
        right = (y - borders.right.slope * x - borders.right.intercept) / math.hypot(
            1.0, borders.right.slope)
        need_left = min(margin, float(left[0])) - OBSTACLE_TOLERANCE
        need_right = min(margin, float(right[0])) - OBSTACLE_TOLERANCE
        return bool(np.all(left[1:] >= need_left) and np.all(right[1:] >= need_right))

    def _line_parameters(self, lane: Lane, row_borders: Lane | None) -> list[np.ndarray]:
        borders = row_borders or PARKED_BORDERS
        return [
            np.array(
                [lane.left.slope, lane.left.intercept, lane.right.slope, lane.right.intercept]
            ),
            np.array(
                [
                    borders.left.slope,
                    borders.left.intercept,
                    borders.right.slope,
                    borders.right.intercept,
                ]
            ),
        ]

    def _obstacle_radii(self, points: np.ndarray) -> np.ndarray:
        """Squared clearance per point: R^2, or the current distance^2 if already inside R.

        A point already closer than R (a plant brushing the side) would make every plan
        infeasible with the paper's constraint; "get no closer" keeps the rover able to move
        away from it instead of stopping for good.
        """
        radius_squared = self.config.obstacle_radius**2
        if not len(points):
            return np.zeros(0)
        current = np.min(self._squared_distances(self._circle_centres(ORIGIN_STATE_ROW),
                                                 points), axis=0)
        return np.minimum(radius_squared, 0.999 * current)

    def _circle_centres(self, states: np.ndarray) -> np.ndarray:
        """(S * C, 2) footprint circle centres of (S, 4) states, stage-major."""
        states = np.asarray(states, float).reshape(-1, STATE_SIZE)
        cosine = states[:, 2] ** 2 - states[:, 3] ** 2
        sine = 2.0 * states[:, 2] * states[:, 3]
        offsets = np.asarray(self.config.circle_offsets)
        x = states[:, 0:1] + offsets[None, :] * cosine[:, None]
        y = states[:, 1:2] + offsets[None, :] * sine[:, None]
        return np.stack([x.ravel(), y.ravel()], axis=1)

    def _select_obstacles(
        self,
        points: np.ndarray,
        radii: np.ndarray,
        states: np.ndarray,
        other_states: np.ndarray | None = None,
    ) -> np.ndarray:
        """(N * K * 3) obstacle parameters: per stage the K points nearest its footprint.

        other_states (N, 4), if given, rank points by distance to the nearer of the two
        trajectories, so a re-solve keeps the points that mattered to both.
        """
        config = self.config
        horizon, slots = config.horizon, config.obstacles_per_stage
        parameters = np.empty((horizon, slots, 3))
        parameters[:, :, 0:2] = PARKED_OBSTACLE
        parameters[:, :, 2] = config.obstacle_radius**2
        if slots == 0 or not len(points):
            return parameters.ravel()
        if not config.select_obstacles:
            count = min(slots, len(points))
            parameters[:, :count, 0:2] = points[:count]
            parameters[:, :count, 2] = radii[:count]
            return parameters.ravel()
        distances = self._footprint_distances(states, points)
        if other_states is not None:
            distances = np.minimum(distances, self._footprint_distances(other_states, points))
        count = min(slots, len(points))
        nearest = np.argpartition(distances, count - 1, axis=1)[:, :count]
        # Order slots by distance so the shifted duals of slot j meet a similar point.
        order = np.take_along_axis(distances, nearest, axis=1).argsort(axis=1)
        nearest = np.take_along_axis(nearest, order, axis=1)
        parameters[:, :count, 0:2] = points[nearest]
        parameters[:, :count, 2] = radii[nearest]
        return parameters.ravel()

    def _footprint_distances(self, states: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(S, M) squared distance from each stage's nearest footprint circle to each point."""
        distances = self._squared_distances(self._circle_centres(states), points)
        return distances.reshape(len(states), self.config.footprint_circles, -1).min(axis=1)

    @staticmethod
    def _squared_distances(positions: np.ndarray, points: np.ndarray) -> np.ndarray:
        difference = positions[:, None, :] - points[None, :, :]
        return np.einsum("ijk,ijk->ij", difference, difference)

    def _violates(self, plan: _Plan, points: np.ndarray, radii: np.ndarray) -> bool:
        """Whether a plan comes closer than allowed to any point, selected or not."""
        if not len(points) or self.config.obstacles_per_stage == 0:
            return False
        distances = self._squared_distances(self._circle_centres(plan.states[1:]), points)
        allowed = np.maximum(np.sqrt(radii) - OBSTACLE_TOLERANCE, 0.0) ** 2
        return bool(np.any(distances < allowed[None, :]))

    def _bounds(self, limits: VelocityLimits) -> tuple[np.ndarray, np.ndarray]:
        lower = np.full(self._decision_size, -np.inf)
        upper = np.full(self._decision_size, np.inf)
        if self._previous_index is None:
            # IPOPT: a fixed variable, removed from the problem (make_parameter).
            lower[self._state_index[0]] = upper[self._state_index[0]] = ORIGIN_STATE
        lower[self._control_index[:, 0]] = limits.linear_min
        upper[self._control_index[:, 0]] = limits.linear_max
        lower[self._control_index[:, 1]] = -limits.angular_max
        upper[self._control_index[:, 1]] = limits.angular_max
        lower[self._slack_index] = 0.0
        return lower, upper

    def _call_solver(self, guess: _Plan, fixed, selection, limits, warm: bool):
        """One solver call from a plan; returns (plan, status, success, iterations)."""
        lower, upper = self._bounds(limits)
        primal = np.zeros(self._decision_size)
        primal[self._state_index] = guess.states
        primal[self._control_index] = guess.controls
        primal[self._slack_index] = np.maximum(guess.slacks, 0.0)
        if self._previous_index is not None:
            primal[self._previous_index] = np.vstack((fixed[-CONTROL_SIZE:], guess.controls))
        primal = np.clip(primal, lower, upper)
        arguments = {
            "x0": primal,
            "p": np.concatenate((fixed, selection)),
            "lbx": lower,
            "ubx": upper,
            "lbg": self._lower_constraints,
            "ubg": self._upper_constraints,
        }
        if warm:
            solver = self._warm_solver
        elif max(abs(value) for value in self._last_command) < 1e-3:
            solver = self._standstill_solver  # at rest: no hurry, and cold solves are slow
        else:
            solver = self._cold_solver
        if warm:
            bound_duals = np.zeros(self._decision_size)
            bound_duals[self._state_index] = guess.state_duals
            bound_duals[self._control_index] = guess.control_duals
            bound_duals[self._slack_index] = guess.slack_duals
            constraint_duals = np.zeros(self._lower_constraints.size)
            constraint_duals[self._constraint_index] = guess.constraint_duals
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

    def _plan_from(self, output: dict) -> _Plan:
        primal = np.asarray(output["x"]).ravel()
        bound_duals = np.asarray(output["lam_x"]).ravel()
        constraint_duals = np.asarray(output["lam_g"]).ravel()
        return _Plan(
            states=primal[self._state_index],
            controls=primal[self._control_index],
            slacks=primal[self._slack_index],
            state_duals=bound_duals[self._state_index],
            control_duals=bound_duals[self._control_index],
            slack_duals=bound_duals[self._slack_index],
            constraint_duals=constraint_duals[self._constraint_index],
        )

    # ------------------------------------------------------------------ warm start

    def _shifted_plan(self, plan: _Plan | None, applied, elapsed: float) -> _Plan | None:
        """The last plan moved into the new rover frame and shifted by the elapsed steps.

        The rover moved by the applied command for `elapsed` seconds; the old plan's states
        are re-expressed relative to that pose, stages shift by round(elapsed / dt), and the
        tail repeats the last control. Duals shift with their stages.
        """
        config = self.config
        if plan is None:
            return None
        shift = round(elapsed / config.time_step)
        if plan.age + shift > config.horizon:
            return None
        pose = integrate_pose(ORIGIN_POSE, float(applied[0]), float(applied[1]), elapsed)
        states = self._extended_states(plan, shift)
        moved = np.empty_like(states)
        moved[:, 0:2] = to_frame(states[:, 0:2], pose)
        moved[:, 2:4] = rotate_half_angle(states[:, 2:4], pose[2])
        moved[0] = ORIGIN_STATE
        keep = np.minimum(np.arange(config.horizon) + shift, config.horizon - 1)
        keep_states = np.minimum(np.arange(config.horizon + 1) + shift, config.horizon)
        return _Plan(
            states=moved,
            controls=plan.controls[keep],
            slacks=plan.slacks[keep],
            state_duals=plan.state_duals[keep_states],
            control_duals=plan.control_duals[keep],
            slack_duals=plan.slack_duals[keep],
            constraint_duals=plan.constraint_duals[keep],
            age=plan.age + shift,
        )

    def _extended_states(self, plan: _Plan, shift: int) -> np.ndarray:
        """States from stage `shift` on, extended past the horizon with the last control."""
        horizon, dt = self.config.horizon, self.config.time_step
        pose = pose_of_state(plan.states[-1])
        linear, angular = (float(value) for value in plan.controls[-1])
        extra = []
        for _ in range(shift):
            pose = integrate_pose(pose, linear, angular, dt)
            extra.append(half_angle_state(pose))
        states = np.vstack([plan.states, *extra]) if extra else plan.states
        return states[shift : shift + horizon + 1]

    def _cold_guess(self, applied, limits: VelocityLimits) -> _Plan:
        """A constant-command rollout: cruise at half speed if the rover stands still."""
        config = self.config
        horizon = config.horizon
        linear, angular = limits.clip(float(applied[0]), float(applied[1]))
        if abs(linear) < 0.05:
            linear = 0.5 * limits.linear_max
        pose = ORIGIN_POSE
        states = [ORIGIN_STATE]
        for _ in range(horizon):
            pose = integrate_pose(pose, linear, angular, config.time_step)
            states.append(half_angle_state(pose))
        return _Plan(
            states=np.array(states),
            controls=np.tile([linear, angular], (horizon, 1)),
            slacks=np.zeros(horizon),
            state_duals=np.zeros((horizon + 1, STATE_SIZE)),
            control_duals=np.zeros((horizon, CONTROL_SIZE)),
            slack_duals=np.zeros(horizon),
            constraint_duals=np.zeros((horizon, self._constraint_stride)),
        )

    # ------------------------------------------------------------------ answers

    def _answer(self, plan: _Plan, status: str, iterations: int,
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
            radii = self._obstacle_radii(points)
        usable = (
            plan is not None
            and plan.age <= self.config.fallback_plan_steps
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
