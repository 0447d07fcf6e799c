"""The NMPC's settings and answers, apart from the solver: cheap to import anywhere.

VelocityLimits, NmpcConfig and the result of one step carry no CasADi, so the ROS parameter
schema, the target approach and the tools read the controller's defaults without building
(or even importing) the optimal-control problem; core.nmpc_problem builds it and
core.nmpc_controller runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from vineyard_nav.core.pose import clamp
from vineyard_nav.core.settings import check_settings, setting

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
        """The command within the limits; a stop when either part is not finite (a NaN would
        pass min/max untouched and reach the wheels)."""
        if not (math.isfinite(linear) and math.isfinite(angular)):
            return 0.0, 0.0
        return (clamp(linear, self.linear_min, self.linear_max),
                clamp(angular, -self.angular_max, self.angular_max))

    @property
    def linear_reach(self) -> float:
        return max(abs(self.linear_min), abs(self.linear_max))


@dataclass(frozen=True, slots=True)
class NmpcConfig:
    """Horizon, weights and solver settings; the defaults are the fast setup the bench measures.

    N = 20 steps of 0.1 s: a 2 s (1 m at 0.5 m/s) look-ahead, well inside the 0.4-6 m the
    camera sees, at the 10 Hz the Clearpath base wants (`vineyard-nav bench nmpc` compares
    N = 10 / 20 / 30).

    The footprint is footprint_circles equal circles of radius obstacle_radius, centred along
    the rover's x axis over footprint_length: centres at -L/2 + L/(2n) + i L/n, so n circles
    of radius sqrt((L/2n)^2 + (W/2)^2) cover the L x W rectangle. One disk must reach the
    corners and so keeps far more room beside the rover than the body needs: a Jackal
    (0.43 m wide) needs a 0.72 m gap with one 0.36 m disk and 0.60 m with two 0.3 m circles,
    which is what lets it pass a box in a 1.5 m row.
    """

    horizon: int = setting(
        20, "N, shooting intervals of the horizon: a longer look-ahead sees curves and "
        "obstacles earlier, and every stage adds to the solve time.", minimum=2, maximum=100)
    time_step: float = setting(
        0.1, "dt [s] of one shooting interval; also the period the plan is shifted by.",
        minimum=0.01, maximum=1.0)
    rk4_substeps: int = setting(
        1, "RK4 steps per shooting interval: more follow the unicycle's arc more closely, "
        "at more solve time; one is far below a millimetre off at these speeds.",
        minimum=1, maximum=10)
    limits: VelocityLimits = field(default_factory=VelocityLimits)
    safety_margin: float = setting(
        0.3, "R [m], the paper's safety margin: the keep-in constraint holds the footprint "
        "centre R inside the row borders, and R is the least obstacle clearance "
        "(0.3 Jackal, 0.4 Husky).", minimum=0.0, maximum=2.0)
    obstacle_clearance: float = setting(
        0.0, "Radius of each footprint circle against obstacle points [m]; the larger of "
        "this and R is used. R is measured from base_link, but a Jackal's corner is 0.333 m "
        "out (a Husky's 0.598 m): set the circles' covering radius plus a margin.",
        minimum=0.0, maximum=2.0)
    footprint_circles: int = setting(
        1, "Circles the footprint is covered by against obstacle points (1: a disk at "
        "base_link, the paper's constraint); more circles fit the body more closely.",
        minimum=1, maximum=5)
    footprint_length: float = setting(
        0.0, "Length [m] along x over which the footprint circles are centred (the rover's "
        "length; 0 with one circle).", minimum=0.0, maximum=3.0)
    lane_weight: float = setting(
        1.0, "K_lane, weight of C_lane (centrality in the lane).", minimum=0.0, maximum=100.0)
    obstacle_lane_weight: float = setting(
        0.2, "K_lane while an obstacle point intrudes on the lane: lower lets the rover leave "
        "the lane centre to pass a box (higher parks it in front); re-measure with `python "
        "-m vineyard_nav.tools.evaluation.lockstep --scenarios obstacle_in_row --set "
        "obstacle_lane_weight=W`.", minimum=0.0, maximum=100.0)
    alignment_weight: float = setting(
        1.0, "K_orient, weight of C_align (alignment with the row's middle line).",
        minimum=0.0, maximum=100.0)
    travel_weight: float = setting(
        10.0, "K_travel, weight of the Meyer travel term: too low parks the rover in front of "
        "a point on the centre line (about 5), too high cuts curves (about 20); re-measure "
        "with `python -m vineyard_nav.tools.evaluation.lockstep --set travel_weight=W`.",
        minimum=0.0, maximum=100.0)
    linear_change_weight: float = setting(
        1.0, "r-term weight on the change of v between stages (and from the applied command).",
        minimum=0.0, maximum=1000.0)
    angular_change_weight: float = setting(
        80.0, "r-term weight on the change of omega: higher trades a smoother omega_std for "
        "slower corrections and a larger offset on curves; re-measure with `python -m "
        "vineyard_nav.tools.evaluation.lockstep --seeds 2 --set angular_change_weight=W`.",
        minimum=0.0, maximum=1000.0)
    keep_in_row_penalty: float = setting(
        200.0, "Exact (L1) penalty on the keep-in slack: larger than any multiplier, so the "
        "slack stays zero whenever the hard keep-in constraint would be feasible.",
        minimum=1.0, maximum=1.0e5)
    centring_width: float = setting(
        2.0, "Widest lane [m] whose C_lane is 1 on its lines: a wider lane's C_lane divides "
        "the offset by this, not by its width, so its pull toward the centre per metre does "
        "not keep falling with the width squared (a 3-4 m row's lane is 2.4-3.4 m; the 1.5 "
        "and 2.5 m rows' lanes are narrower and unchanged). Lower centres harder in more "
        "lanes and makes passing a box costlier; re-measure with `vineyard-nav eval "
        "--lockstep --randomised 2 --families wide straight`.", minimum=0.1, maximum=100.0)
    # Off by default: on the drawn curved family it adds angular chatter without closing the
    # MAE gap to the baseline, whose cause is the fitted lane sitting off the bend's centre.
    # Re-measure with `vineyard-nav eval --lockstep --randomised 2 --families curved straight`.
    curvature_window: float = setting(
        0.0, "Metres driven over which the row follower measures the row's curvature from "
        "how the tracked lane turns (odometry heading plus lane heading), to bend the lane "
        "and border lines by: longer is steadier and lags a bend's start by half of it; 0 "
        "keeps the straight tangents.", minimum=0.0, maximum=20.0)
    minimum_lane_width: float = setting(
        0.1, "Floor on the lane width inside C_lane [m], so lines crossing ahead never make it "
        "singular.", minimum=0.01, maximum=2.0)
    obstacles_per_stage: int = setting(
        6, "Obstacle points constrained per stage: the nearest to the warm-start trajectory. "
        "More keeps more of a cluttered row in the problem, each costs solve time.",
        minimum=0, maximum=500)
    select_obstacles: bool = setting(
        True, "Constrain each stage by its nearest points only; false puts every point at "
        "every stage (the naive setup; needs obstacles_per_stage >= the point count).")
    obstacle_reach_margin: float = setting(
        0.5, "Points further than the horizon's reach plus this [m] cannot matter to any plan "
        "and are dropped before selection.", minimum=0.0, maximum=5.0)
    recheck_obstacles: bool = setting(
        True, "Re-solve once when the optimum comes too close to a point that was not "
        "selected.")
    max_iterations: int = setting(
        60, "Iteration cap per solve; a capped solve answers with its checked iterate or the "
        "shifted plan.", minimum=1, maximum=10_000)
    max_wall_time: float = setting(
        0.05, "Wall-time cap per solve [s], half the 0.1 s control period (IPOPT only; FATROP "
        "has the iteration cap).", minimum=0.001, maximum=60.0)
    tolerance: float = setting(
        1e-4, "IPOPT's scaled KKT tolerance: looser saves warm iterations, tighter buys "
        "precision no 0.5 m/s rover acts on; re-measure with `vineyard-nav bench nmpc`.",
        minimum=1e-10, maximum=1.0)
    acceptable_iterations: int = setting(
        1, "IPOPT stops at the first iterate within 10 x tolerance whose constraints hold to "
        "acceptable_constraint_violation: 1 makes most warm solves one iteration, at a little "
        "complementarity left; re-measure with `vineyard-nav bench nmpc`.",
        minimum=0, maximum=100)
    acceptable_constraint_violation: float = setting(
        1e-4, "Constraint violation an acceptable iterate may keep [m or m^2]: small, so a "
        "centimetre-deep obstacle violation never counts as acceptable.",
        minimum=1e-10, maximum=1.0)
    warm_start: bool = setting(
        True, "Start from the shifted primal and dual plan with IPOPT's warm-start options; "
        "false restarts from the previous solution as it stands (not shifted), as do-mpc "
        "does.")
    warm_start_mu: float = setting(
        1e-5, "Barrier parameter a warm start resumes at: lower keeps the one-iteration answer "
        "closer to the converged path for the same iterations; re-measure with "
        "`vineyard-nav bench nmpc`.", minimum=1e-12, maximum=1.0)
    symbolic: str = setting(
        "sx", "CasADi graph: sx (scalar, fast to evaluate) or mx (the naive setup).",
        choices=("sx", "mx"))
    expand: bool = setting(
        True, "Expand MX graphs to SX before the solver builds its derivatives.")
    solver: str = setting(
        "ipopt", "ipopt, or fatrop (structure-exploiting; the same formulation re-laid out).",
        choices=("ipopt", "fatrop"))
    standstill_wall_time: float = setting(
        0.25, "Wall-time cap of a cold solve while the rover stands still [s]: nothing is lost "
        "by thinking longer, and a cold solve in front of an obstacle needs tens of "
        "iterations a loaded machine does not finish in max_wall_time.",
        minimum=0.001, maximum=60.0)
    fallback_plan_steps: int = setting(
        5, "The shifted previous plan stands in for failed solves for at most this many "
        "time steps of real time, whatever the frame rate; then the answer is a stop: a "
        "stale plan drives blind to what changed since.",
        minimum=0, maximum=100)
    warm_up: bool = setting(
        True, "Solve twice on a typical row at construction so the first real step is not "
        "the slow one.")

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
        check_settings(self)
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
