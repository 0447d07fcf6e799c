"""Path metrics exactly as the paper's evaluation tool computes them, plus cleaner variants.

The paper (PIC4rl_gym nav_metrics) samples pose and twist at about 15 Hz and reports:
clearance time (first sample to goal), v_avg (mean measured linear speed), omega_std
(population std of measured angular velocity), MAE / MSE of the lateral coordinate against
the row centre (the midpoint of the two plant rows at the robot's x) and the cumulative
heading average (signed mean bearing from the robot to the final goal). Those names keep
that meaning here; the perpendicular-offset and heading-to-row variants carry their own names.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vineyard_nav.core.pose import wrap_angles


@dataclass
class RunLog:
    """Ground truth sampled during one run (arrays of equal length, one row per sample)."""

    time: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    linear: np.ndarray  # measured linear speed [m/s]
    angular: np.ndarray  # measured angular speed [rad/s]
    paper_offset: np.ndarray  # y minus the row-centre y interpolated at the robot's x
    perpendicular_offset: np.ndarray  # signed distance to the reference (centre/lane) line
    heading_error: np.ndarray  # yaw minus the reference heading at the closest point
    progress: np.ndarray  # arc length along the reference [m]
    clearance: np.ndarray  # footprint distance to the nearest plant/post/obstacle [m]
    goal: tuple[float, float] = (0.0, 0.0)
    reached_goal: bool = False
    collided: bool = False
    collision_with: str = ""
    extras: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        lengths = {len(np.asarray(value)) for value in (
            self.time, self.x, self.y, self.yaw, self.linear, self.angular, self.paper_offset,
            self.perpendicular_offset, self.heading_error, self.progress, self.clearance)}
        if len(lengths) != 1:
            raise ValueError(f"RunLog arrays have different lengths: {sorted(lengths)}")


def resample(log: RunLog, rate: float = 15.0) -> RunLog:
    """Samples at the evaluation tool's rate, nearest earlier sample (as a subscriber sees)."""
    if len(log.time) < 2:
        return log
    times = np.arange(log.time[0], log.time[-1] + 1e-9, 1.0 / rate)
    index = np.clip(np.searchsorted(log.time, times, side="right") - 1, 0, len(log.time) - 1)
    pick = {name: np.asarray(getattr(log, name))[index] for name in (
        "x", "y", "yaw", "linear", "angular", "paper_offset", "perpendicular_offset",
        "heading_error", "progress", "clearance")}
    return RunLog(time=times, goal=log.goal, reached_goal=log.reached_goal,
                  collided=log.collided, collision_with=log.collision_with,
                  extras=dict(log.extras), **pick)


def paper_metrics(log: RunLog) -> dict[str, float]:
    """The six columns of the paper's Table I, computed as its evaluation tool does."""
    if len(log.time) == 0:
        return {key: float("nan") for key in (
            "clearance_time", "cumulative_heading_average", "v_avg", "omega_std", "mae", "mse")}
    offset = np.asarray(log.paper_offset, dtype=float)
    bearing = wrap_angles(np.arctan2(log.goal[1] - log.y, log.goal[0] - log.x) - log.yaw)
    return {
        "clearance_time": float(log.time[-1] - log.time[0]),
        "cumulative_heading_average": float(np.mean(bearing)),
        "v_avg": float(np.mean(log.linear)),
        "omega_std": float(np.std(log.angular)),
        "mae": float(np.mean(np.abs(offset))),
        "mse": float(np.mean(offset**2)),
    }


def cleaner_metrics(log: RunLog) -> dict[str, float]:
    """Variants that do not depend on the row being aligned with the world x axis."""
    if len(log.time) == 0:
        return {}
    perpendicular = np.asarray(log.perpendicular_offset, dtype=float)
    heading = wrap_angles(log.heading_error)
    return {
        "perpendicular_mae": float(np.mean(np.abs(perpendicular))),
        "perpendicular_mse": float(np.mean(perpendicular**2)),
        "perpendicular_max": float(np.max(np.abs(perpendicular))),
        "heading_error_mae": float(np.mean(np.abs(heading))),
        "heading_std": float(np.std(heading)),
        "min_clearance": float(np.min(log.clearance)),
        "distance": float(log.progress[-1] - log.progress[0]),
    }


def run_metrics(log: RunLog, rate: float = 15.0) -> dict[str, float | bool | str]:
    """Everything one run reports: paper metrics at the tool's rate, variants, outcome."""
    sampled = resample(log, rate)
    return {
        **paper_metrics(sampled),
        **cleaner_metrics(sampled),
        "success": bool(log.reached_goal and not log.collided),
        "collided": bool(log.collided),
        "collision_with": log.collision_with,
        **log.extras,
    }


def aggregate(runs: list[dict[str, float | bool | str]]) -> dict[str, tuple[float, float]]:
    """Mean and population std of every numeric metric over seeds (Table I's a +- b)."""
    keys = [k for k, v in runs[0].items() if isinstance(v, int | float)] if runs else []
    table = {}
    for key in keys:
        values = np.array([float(run[key]) for run in runs if key in run], dtype=float)
        table[key] = (float(np.nanmean(values)), float(np.nanstd(values)))
    return table
