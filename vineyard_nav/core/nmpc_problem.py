"""The paper's optimal-control problem, built once as a CasADi NLP for IPOPT or FATROP.

Over a horizon of N stages in the CURRENT rover frame (rover at the origin heading along x):

    minimise   sum_k [ K_lane C_lane(x_k+1) + K_orient C_align(x_k+1)     (Lagrange term)
                       + du_k^T diag(r_v, r_omega) du_k + P s_k+1 ]       (r-term, keep-in slack)
               - K_travel travel(x_N)                                     (Meyer term)
    subject to x_k+1 = F(x_k, u_k)  (RK4 of the quaternion unicycle), u_k within the limits,
               |c_j(x_k+1) - o_i|^2 >= rho_i^2 for every footprint circle j and selected point i,
               R inside both raw row borders, up to the slack s_k+1 >= 0.

Multiple shooting keeps every constraint stage-local. All per-step data (lane and border
lines, the row's bend, K_lane, the previous command, the selected obstacle points and their
radii) enter as parameters and the limits as bounds, so one build serves every step.

On a curved row the lane and border lines are the tangents of parabolas y = b + a x + c x^2
sharing the bend c (rows are planted parallel), and every stage evaluates them at its own
depth x1: a straight lane on a bend asks the plan to leave the row, by (x - x_t)^2 c at a
depth x from the tangent point x_t. With c = 0 every term is the straight-line one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import casadi as ca
import numpy as np

from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.core.nmpc_config import NmpcConfig, VelocityLimits
from vineyard_nav.core.unicycle import CONTROL_SIZE, ORIGIN_STATE, STATE_SIZE, discrete_model

# Unused obstacle slots sit this far behind the rover: out of reach of any plan, yet close
# enough that their constraint gradients (2 * distance) do not distort IPOPT's scaling.
PARKED_OBSTACLE = (-50.0, 0.0)
# Stand-in borders when the caller gives none: the keep-in constraint is then inactive.
PARKED_BORDERS = Lane(Line(0.0, 1.0e3), Line(0.0, -1.0e3))
ORIGIN_STATE_ROW = np.array([ORIGIN_STATE], dtype=float)
# The lane parameter: both lines' slope and intercept, then the bend c they share.
LANE_SIZE = 5


# ------------------------------------------------------------------ the paper's cost terms

def lane_edges(state, lane, bend=0.0):
    """Lane lines, bent by c x^2, evaluated at the stage's depth x1: (y_left, y_right)."""
    curve = bend * state[0] ** 2
    return lane[0] * state[0] + lane[1] + curve, lane[2] * state[0] + lane[3] + curve


def lane_cost(state, lane, minimum_width: float, centring_width: float = math.inf, bend=0.0):
    """The paper's C_lane: 0 on the lane centre, 1 on either lane line of a lane up to
    centring_width wide.

    Its expanded form equals ((2 y - (y_l + y_r)) / (y_l - y_r))^2, whose pull per metre of
    offset falls with the width squared: in a 3-4 m row a rover 0.15 m off the centre takes
    seconds to come back. Beyond centring_width the width in the denominator stays at it,
    so a wide lane pulls toward its centre per metre as hard as a lane that wide. The width
    also gets a floor so that lines that cross ahead of the rover never make it singular.
    """
    left, right = lane_edges(state, lane, bend)
    width = ca.fmax(left - right, minimum_width)
    if math.isfinite(centring_width):
        width = ca.fmin(width, max(centring_width, minimum_width))
    return ((2.0 * state[1] - left - right) / width) ** 2


def alignment_cost(state, lane, bend=0.0):
    """C_align = 2 (1 - cos(theta - atan(a_avg))), zero when aligned with the middle line.

    The paper's (a_avg - tan theta)^2 divides by cos theta: it is singular at 90 deg
    (where the fallback is needed most) and has a second minimum a half-turn away, facing
    backwards. This form is smooth for every heading with a single minimum at alignment;
    near it, it is (theta - atan a_avg)^2, which is the paper's term to second order for a
    row straight ahead (and that term divided by (1 + a_avg^2)^2 otherwise).
    cos theta = x3^2 - x4^2 and sin theta = 2 x3 x4, so no trigonometry enters the graph.
    On a bend the middle line's slope is the one at the stage's depth, a + 2 c x1.
    """
    slope = 0.5 * (lane[0] + lane[2]) + 2.0 * bend * state[0]
    cosine = state[2] ** 2 - state[3] ** 2
    sine = 2.0 * state[2] * state[3]
    return 2.0 * (1.0 - (cosine + slope * sine) / ca.sqrt(1.0 + slope**2))


def travel(state, lane):
    """Distance travelled along the middle line (the Meyer term, to be maximised)."""
    slope = 0.5 * (lane[0] + lane[2])
    return (state[0] + slope * state[1]) / ca.sqrt(1.0 + slope**2)


def keep_in_margins(state, borders, margin: float, bend=0.0):
    """Signed clearances to the (bent) row borders shifted inward by R (>= 0 means inside)."""
    curve, turn = bend * state[0] ** 2, 2.0 * bend * state[0]
    left = (borders[0] * state[0] + borders[1] + curve - state[1]) / ca.sqrt(
        1.0 + (borders[0] + turn) ** 2)
    right = (state[1] - borders[2] * state[0] - borders[3] - curve) / ca.sqrt(
        1.0 + (borders[2] + turn) ** 2)
    return ca.vertcat(left - margin, right - margin)


class StageFunctions(NamedTuple):
    """Cost and constraint pieces of one stage as SX functions, shared by every NLP layout.

    Our SX graphs inline them; the naive MX graph calls them per stage, as do-mpc does with
    its model, cost and constraint functions.
    """

    tracking: ca.Function  # K_lane C_lane + K_orient C_align of x_k+1
    smoothing: ca.Function  # the r-term of u_k and the keep-in slack penalty
    constraints: ca.Function  # obstacle clearances and keep-in margins of x_k+1
    model: ca.Function  # x_k+1 = F(x_k, u_k)
    travel: ca.Function  # the Meyer term of x_N


def stage_functions(config: NmpcConfig) -> StageFunctions:
    slots = config.obstacles_per_stage
    state = ca.SX.sym("x", STATE_SIZE)
    control = ca.SX.sym("u", CONTROL_SIZE)
    before = ca.SX.sym("u_before", CONTROL_SIZE)
    slack = ca.SX.sym("s")
    lane = ca.SX.sym("lane", LANE_SIZE)
    borders = ca.SX.sym("borders", 4)
    obstacles = ca.SX.sym("obstacles", 3 * slots)
    lane_weight = ca.SX.sym("lane_weight")
    lines, bend = lane[0:4], lane[4]

    change = control - before
    tracking = lane_weight * lane_cost(
        state, lines, config.minimum_lane_width, config.centring_width, bend
    ) + config.alignment_weight * alignment_cost(state, lines, bend)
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
    margins = keep_in_margins(state, borders, config.safety_margin, bend)
    constraints = ca.vertcat(*clearances, margins + slack)
    return StageFunctions(
        ca.Function("tracking", [state, lane, lane_weight], [tracking]),
        ca.Function("smoothing", [control, before, slack], [smoothing]),
        ca.Function("stage_constraints", [state, slack, obstacles, borders, lane],
                    [constraints]),
        discrete_model(config.time_step, config.rk4_substeps),
        ca.Function("travel", [state, lane], [-config.travel_weight * travel(state, lines)]),
    )


# ------------------------------------------------------------------ NLP layouts

@dataclass(frozen=True, slots=True)
class NlpLayout:
    """Where each stage's variables and constraints sit in the NLP's vectors."""

    state_index: np.ndarray  # (N + 1, 4)
    control_index: np.ndarray  # (N, 2)
    slack_index: np.ndarray  # (N,)
    # FATROP carries the previous command in the state: (N + 1, 2); IPOPT has none.
    previous_index: np.ndarray | None
    decision_size: int
    # Block k of the constraints (dynamics, obstacles, keep-in of x_k+1), shifted as one.
    constraint_index: np.ndarray  # (N, stride)
    equality: np.ndarray  # per constraint row: an equality (= 0) or an inequality (>= 0)

    @property
    def constraint_stride(self) -> int:
        return self.constraint_index.shape[1]

    @property
    def lower_constraints(self) -> np.ndarray:
        return np.zeros(self.equality.size)

    @property
    def upper_constraints(self) -> np.ndarray:
        return np.where(self.equality, 0.0, np.inf)

    def bounds(self, limits: VelocityLimits) -> tuple[np.ndarray, np.ndarray]:
        """Decision bounds: the input limits, s >= 0 and (IPOPT) the fixed initial state."""
        lower = np.full(self.decision_size, -np.inf)
        upper = np.full(self.decision_size, np.inf)
        if self.previous_index is None:
            # IPOPT: a fixed variable, removed from the problem (make_parameter).
            lower[self.state_index[0]] = upper[self.state_index[0]] = ORIGIN_STATE
        lower[self.control_index[:, 0]] = limits.linear_min
        upper[self.control_index[:, 0]] = limits.linear_max
        lower[self.control_index[:, 1]] = -limits.angular_max
        upper[self.control_index[:, 1]] = limits.angular_max
        lower[self.slack_index] = 0.0
        return lower, upper


def obstacle_rows(config: NmpcConfig) -> int:
    """Obstacle constraints per stage: each selected point against each circle."""
    return config.obstacles_per_stage * config.footprint_circles


def ipopt_nlp(config: NmpcConfig, symbol, pieces: StageFunctions, parameters
              ) -> tuple[dict, NlpLayout]:
    """Stage-interleaved multiple shooting: [x_k, u_k, s_k+1] ... x_N.

    Constraint block k: x_k+1 - F(x_k, u_k), then the obstacle and keep-in constraints
    of x_k+1, so that block k of the duals shifts as one piece.
    """
    lane, borders, lane_weight, previous, obstacles = parameters
    horizon = config.horizon
    states = [symbol.sym(f"x_{k}", STATE_SIZE) for k in range(horizon + 1)]
    controls = [symbol.sym(f"u_{k}", CONTROL_SIZE) for k in range(horizon)]
    slacks = [symbol.sym(f"s_{k + 1}") for k in range(horizon)]
    cost = pieces.travel(states[horizon], lane)
    blocks, decision = [], []
    for k in range(horizon):
        before = previous if k == 0 else controls[k - 1]
        cost += pieces.tracking(states[k + 1], lane, lane_weight)
        cost += pieces.smoothing(controls[k], before, slacks[k])
        blocks.append(states[k + 1] - pieces.model(states[k], controls[k]))
        blocks.append(pieces.constraints(states[k + 1], slacks[k], obstacles[k], borders, lane))
        decision += [states[k], controls[k], slacks[k]]
    decision.append(states[horizon])
    stride = STATE_SIZE + CONTROL_SIZE + 1
    starts = stride * np.arange(horizon + 1)
    constraint_stride = STATE_SIZE + obstacle_rows(config) + 2
    constraint_index = np.arange(horizon * constraint_stride).reshape(horizon, constraint_stride)
    equality = np.zeros(constraint_index.size, dtype=bool)
    equality[constraint_index[:, :STATE_SIZE].ravel()] = True
    layout = NlpLayout(
        state_index=starts[:, None] + np.arange(STATE_SIZE),
        control_index=starts[:-1, None] + STATE_SIZE + np.arange(CONTROL_SIZE),
        slack_index=starts[:-1] + STATE_SIZE + CONTROL_SIZE,
        previous_index=None,
        decision_size=stride * horizon + STATE_SIZE,
        constraint_index=constraint_index,
        equality=equality,
    )
    return {"x": ca.vertcat(*decision), "f": cost, "g": ca.vertcat(*blocks)}, layout


def fatrop_nlp(config: NmpcConfig, symbol, pieces: StageFunctions, parameters
               ) -> tuple[dict, NlpLayout]:
    """The optimal-control layout FATROP's structure detection needs.

    The state carries the previous command (p_k = u_k-1) so the r-term is stage-local;
    the slack s_k+1 is a control of stage k; the initial state is an equality constraint;
    obstacle and keep-in constraints of x_k+1 are written on F(x_k, u_k), so that every
    constraint belongs to one stage.
    """
    lane, borders, lane_weight, previous, obstacles = parameters
    horizon = config.horizon
    states = [symbol.sym(f"x_{k}", STATE_SIZE) for k in range(horizon + 1)]
    befores = [symbol.sym(f"p_{k}", CONTROL_SIZE) for k in range(horizon + 1)]
    controls = [symbol.sym(f"u_{k}", CONTROL_SIZE) for k in range(horizon)]
    slacks = [symbol.sym(f"s_{k + 1}") for k in range(horizon)]
    cost = pieces.travel(states[horizon], lane)
    blocks, decision, equality, index = [], [], [], []
    count = 0
    for k in range(horizon):
        following = pieces.model(states[k], controls[k])
        cost += pieces.tracking(states[k + 1], lane, lane_weight)
        cost += pieces.smoothing(controls[k], befores[k], slacks[k])
        blocks += [states[k + 1] - following, befores[k + 1] - controls[k]]
        dynamics = list(range(count, count + STATE_SIZE))
        equality += [True] * (STATE_SIZE + CONTROL_SIZE)
        count += STATE_SIZE + CONTROL_SIZE
        if k == 0:
            blocks += [states[0] - ca.DM(ORIGIN_STATE), befores[0] - previous]
            equality += [True] * (STATE_SIZE + CONTROL_SIZE)
            count += STATE_SIZE + CONTROL_SIZE
        blocks.append(pieces.constraints(following, slacks[k], obstacles[k], borders, lane))
        rows = obstacle_rows(config) + 2
        equality += [False] * rows
        index.append(dynamics + list(range(count, count + rows)))
        count += rows
        decision += [states[k], befores[k], controls[k], slacks[k]]
    decision += [states[horizon], befores[horizon]]
    stride = STATE_SIZE + 2 * CONTROL_SIZE + 1
    starts = stride * np.arange(horizon + 1)
    layout = NlpLayout(
        state_index=starts[:, None] + np.arange(STATE_SIZE),
        control_index=starts[:-1, None] + STATE_SIZE + CONTROL_SIZE + np.arange(2),
        slack_index=starts[:-1] + STATE_SIZE + 2 * CONTROL_SIZE,
        previous_index=starts[:, None] + STATE_SIZE + np.arange(CONTROL_SIZE),
        decision_size=stride * horizon + STATE_SIZE + CONTROL_SIZE,
        constraint_index=np.array(index),
        equality=np.array(equality),
    )
    return {"x": ca.vertcat(*decision), "f": cost, "g": ca.vertcat(*blocks)}, layout


# ------------------------------------------------------------------ solvers

def ipopt_options(config: NmpcConfig, warm: bool, wall_time: float | None = None) -> dict:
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
        ipopt.update({"warm_start_init_point": "yes", "mu_init": config.warm_start_mu})
        ipopt.update({f"warm_start_{name}": 1e-6 for name in (
            "bound_push", "bound_frac", "slack_bound_push", "slack_bound_frac",
            "mult_bound_push")})
    return {"ipopt": ipopt, "print_time": False, "expand": config.expand,
            "error_on_fail": False}


def fatrop_options(config: NmpcConfig, equality: np.ndarray) -> dict:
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


@dataclass(frozen=True, slots=True)
class NmpcProblem:
    """The NLP's layout and its solvers: cold, warm (shifted primal-dual start) and the
    standstill one (a longer wall-time cap while the rover stands still)."""

    layout: NlpLayout
    cold_solver: ca.Function
    warm_solver: ca.Function
    standstill_solver: ca.Function


def build_problem(config: NmpcConfig) -> NmpcProblem:
    """Build the NLP and its solvers once; per-step data enter as parameters and bounds."""
    horizon, slots = config.horizon, config.obstacles_per_stage
    symbol = ca.SX if config.symbolic == "sx" else ca.MX
    pieces = stage_functions(config)
    lane = symbol.sym("lane", LANE_SIZE)
    borders = symbol.sym("borders", 4)
    lane_weight = symbol.sym("lane_weight")
    previous = symbol.sym("u_prev", CONTROL_SIZE)
    obstacles = symbol.sym("obstacles", 3 * slots * horizon)
    per_stage = [obstacles[3 * slots * k : 3 * slots * (k + 1)] for k in range(horizon)]
    parameters = (lane, borders, lane_weight, previous, per_stage)
    layout_of = fatrop_nlp if config.solver == "fatrop" else ipopt_nlp
    nlp, layout = layout_of(config, symbol, pieces, parameters)
    # The order of fixed_parameters, then the obstacle selection.
    nlp["p"] = ca.vertcat(lane, borders, lane_weight, previous, obstacles)
    if config.solver == "fatrop":
        solver = ca.nlpsol("nmpc_fatrop", "fatrop", nlp, fatrop_options(config, layout.equality))
        return NmpcProblem(layout, solver, solver, solver)
    cold = ca.nlpsol("nmpc_cold", "ipopt", nlp, ipopt_options(config, False))
    standstill = (
        ca.nlpsol("nmpc_standstill", "ipopt", nlp,
                  ipopt_options(config, False, config.standstill_wall_time))
        if config.standstill_wall_time > config.max_wall_time
        else cold
    )
    warm = (
        ca.nlpsol("nmpc_warm", "ipopt", nlp, ipopt_options(config, True))
        if config.warm_start
        else cold
    )
    return NmpcProblem(layout, cold, warm, standstill)


# ------------------------------------------------------------------ per-step parameters

def fixed_parameters(lane: Lane, row_borders: Lane | None, lane_weight: float,
                     applied, bend: float = 0.0) -> np.ndarray:
    """Lane lines and the bend, border lines, K_lane and the previous command (the tail: the
    FATROP layout's initial p_0 is read from there), in the order build_problem declares
    them."""
    borders = row_borders or PARKED_BORDERS
    return np.concatenate([
        np.array([lane.left.slope, lane.left.intercept, lane.right.slope, lane.right.intercept,
                  bend]),
        np.array([borders.left.slope, borders.left.intercept, borders.right.slope,
                  borders.right.intercept]),
        [lane_weight],
        np.asarray(applied, dtype=float),
    ])


def horizon_reach(config: NmpcConfig, limits: VelocityLimits) -> float:
    """How far from base_link a point can matter to any plan of this horizon [m]."""
    return (
        limits.linear_reach * config.horizon * config.time_step
        + config.obstacle_radius
        + max(abs(offset) for offset in config.circle_offsets)
        + config.obstacle_reach_margin
    )


def reachable_points(config: NmpcConfig, points: np.ndarray, limits: VelocityLimits
                     ) -> np.ndarray:
    """(M, 2) points without those no plan can come near (only in our selective setup)."""
    points = points.reshape(-1, 2).astype(float)
    if not config.select_obstacles or not len(points):
        return points
    reach = horizon_reach(config, limits)
    return points[np.einsum("ij,ij->i", points, points) <= reach**2]


def lane_weight_for(config: NmpcConfig, lane: Lane, points: np.ndarray,
                    limits: VelocityLimits | None = None, bend: float = 0.0) -> float:
    """K_lane for this step: obstacle_lane_weight while a point intrudes on the lane.

    C_lane charges a detour at every stage of the horizon, the travel term rewards it only
    once: with K_lane = 1 a rover facing a box that leaves room to pass on one side prefers
    to park in front of it (a local optimum it never leaves). While something stands in the
    lane (within the obstacle radius of it, ahead of the rear footprint circle) centrality
    yields, and the keep-in constraint still holds the rover R inside the row. It yields to
    the paper's width-relative pull: in a lane wider than centring_width the weight is
    scaled down by (centring_width / width)^2, which undoes the cap on C_lane's width.
    """
    if not len(points) or config.obstacle_lane_weight >= config.lane_weight:
        return config.lane_weight
    x, y = points[:, 0], points[:, 1]
    reach = config.obstacle_radius
    reach_of_horizon = horizon_reach(config, limits or config.limits)  # whatever the selection
    ahead = (x > min(config.circle_offsets) - reach) & (x * x + y * y <= reach_of_horizon**2)
    curve = bend * x * x
    inside = (y < lane.left.slope * x + lane.left.intercept + curve + reach) & (
        y > lane.right.slope * x + lane.right.intercept + curve - reach)
    if np.any(ahead & inside):
        width = lane.width_at(0.0)
        relative = min(1.0, config.centring_width / width) if width > 0.0 else 1.0
        return config.obstacle_lane_weight * relative**2
    return config.lane_weight


def circle_centres(states: np.ndarray, offsets: tuple[float, ...]) -> np.ndarray:
    """(S * C, 2) footprint circle centres of (S, 4) states, stage-major."""
    states = np.asarray(states, float).reshape(-1, STATE_SIZE)
    cosine = states[:, 2] ** 2 - states[:, 3] ** 2
    sine = 2.0 * states[:, 2] * states[:, 3]
    offsets = np.asarray(offsets)
    x = states[:, 0:1] + offsets[None, :] * cosine[:, None]
    y = states[:, 1:2] + offsets[None, :] * sine[:, None]
    return np.stack([x.ravel(), y.ravel()], axis=1)


def squared_distances(positions: np.ndarray, points: np.ndarray) -> np.ndarray:
    difference = positions[:, None, :] - points[None, :, :]
    return np.einsum("ijk,ijk->ij", difference, difference)


def footprint_distances(config: NmpcConfig, states: np.ndarray, points: np.ndarray
                        ) -> np.ndarray:
    """(S, M) squared distance from each stage's nearest footprint circle to each point."""
    distances = squared_distances(circle_centres(states, config.circle_offsets), points)
    return distances.reshape(len(states), config.footprint_circles, -1).min(axis=1)


def obstacle_radii(config: NmpcConfig, points: np.ndarray) -> np.ndarray:
    """Squared clearance per point: rho^2, or the current distance^2 if already inside it.

    A point already closer than the obstacle radius (a plant brushing the side) would make
    every plan infeasible with the paper's constraint; "get no closer" keeps the rover able
    to move away from it instead of stopping for good.
    """
    radius_squared = config.obstacle_radius**2
    if not len(points):
        return np.zeros(0)
    current = np.min(squared_distances(circle_centres(ORIGIN_STATE_ROW, config.circle_offsets),
                                       points), axis=0)
    return np.minimum(radius_squared, 0.999 * current)


def select_obstacles(config: NmpcConfig, points: np.ndarray, radii: np.ndarray,
                     states: np.ndarray, other_states: np.ndarray | None = None
                     ) -> np.ndarray:
    """(N * K * 3) obstacle parameters: per stage the K points nearest its footprint.

    other_states (N, 4), if given, rank points by distance to the nearer of the two
    trajectories, so a re-solve keeps the points that mattered to both.
    """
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
    distances = footprint_distances(config, states, points)
    if other_states is not None:
        distances = np.minimum(distances, footprint_distances(config, other_states, points))
    count = min(slots, len(points))
    nearest = np.argpartition(distances, count - 1, axis=1)[:, :count]
    # Order slots by distance so the shifted duals of slot j meet a similar point.
    order = np.take_along_axis(distances, nearest, axis=1).argsort(axis=1)
    nearest = np.take_along_axis(nearest, order, axis=1)
    parameters[:, :count, 0:2] = points[nearest]
    parameters[:, :count, 2] = radii[nearest]
    return parameters.ravel()
