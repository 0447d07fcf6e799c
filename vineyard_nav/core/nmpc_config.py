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
