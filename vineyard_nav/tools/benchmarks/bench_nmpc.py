"""Closed-loop NMPC solve-time bench: our setup against the naive (do-mpc style) one.

Both controllers drive the same simulated row, with plant points along both borders and a few
bushes leaning into the lane, so the times are steady-state warm solves, not cold one-offs.
The naive setup is the same formulation built as do-mpc builds it: MX graph without expand,
cold start, every obstacle point constrained at every stage. The trajectory difference shows
that the speed-up does not come from solving a different problem.

Run with `python -m vineyard_nav.tools.benchmarks.bench_nmpc [--json]`.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from vineyard_nav.core.geometry import Lane, LaneMode, Line, apply_safety_margin, lane_for_mode
from vineyard_nav.core.nmpc_config import NmpcConfig, naive_config
from vineyard_nav.core.nmpc_controller import NmpcController

ROW_WIDTH = 2.2
ROW_LENGTH = 40.0
PLANT_SPACING = 0.1
# Bushes leaning into the lane (world x, y): the rover has to weave around them.
BUSHES = ((1.2, 0.5), (1.25, 0.45), (2.2, -0.45), (3.5, 0.4))
# What the camera would see: points ahead in this depth range (metres).
VIEW_DEPTH = (0.3, 6.0)
START = (0.0, 0.2, math.radians(5.0))
WARM_UP_STEPS = 5


def world_points(seed: int = 0) -> np.ndarray:
    """Plant points along both borders, jittered, plus the bushes."""
    generator = np.random.default_rng(seed)
    along = np.arange(-2.0, ROW_LENGTH, PLANT_SPACING)
    rows = []
    for side in (1.0, -1.0):
        lateral = side * (0.5 * ROW_WIDTH + np.abs(generator.normal(0.0, 0.05, along.size)))
        rows.append(np.column_stack((along, lateral)))
    return np.vstack([*rows, np.array(BUSHES)])


def to_rover(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    x, y, theta = pose
    cosine, sine = math.cos(theta), math.sin(theta)
    shifted = points - (x, y)
    forward = cosine * shifted[:, 0] + sine * shifted[:, 1]
    left = -sine * shifted[:, 0] + cosine * shifted[:, 1]
    return np.column_stack((forward, left))


def visible(points: np.ndarray, count: int) -> np.ndarray:
    """The `count` nearest points in view: a fixed-size raw cloud, as the bench needs."""
    if count == 0:
        return np.zeros((0, 2))
    ahead = points[(points[:, 0] >= VIEW_DEPTH[0]) & (points[:, 0] <= VIEW_DEPTH[1])]
    order = np.argsort(np.einsum("ij,ij->i", ahead, ahead))
    return ahead[order[:count]]


def row_borders(pose: tuple[float, float, float]) -> Lane:
    """The straight row's borders in the rover frame (what a perfect fitter reports)."""
    _, y, theta = pose
    slope = math.tan(-theta)
    half = 0.5 * ROW_WIDTH
    lines = []
    for border in (half, -half):
        # y_r = slope * x_r + b: the border y_w = border crosses the rover's y axis here.
        intercept = (border - y) / math.cos(theta)
        lines.append(Line(slope, intercept))
    return Lane(*lines)


def move(pose, linear: float, angular: float, duration: float):
    x, y, theta = pose
    middle = theta + 0.5 * angular * duration
    return (
        x + linear * duration * math.cos(middle),
        y + linear * duration * math.sin(middle),
        theta + angular * duration,
    )


def closed_loop(controller: NmpcController, count: int, steps: int) -> dict:
    """Drive the row for `steps` periods; solve times in ms and the visited positions."""
    points = world_points()
    pose = START
    margin = controller.config.safety_margin
    dt = controller.config.time_step
    times, iterations, positions, fallbacks = [], [], [], 0
    for _ in range(steps):
        positions.append(pose[:2])
        borders = row_borders(pose)
        lane = apply_safety_margin(
            lane_for_mode(borders.left, borders.right, LaneMode.CENTRE), margin
        )
        result = controller.step(lane, borders, visible(to_rover(points, pose), count))
        times.append(1e3 * result.solve_time)
        iterations.append(result.iterations)
        fallbacks += result.used_fallback
        pose = move(pose, *result.command, dt)
    positions.append(pose[:2])
    steady = np.array(times[WARM_UP_STEPS:])
    return {
        "median_ms": float(np.median(steady)),
        "p95_ms": float(np.percentile(steady, 95)),
        "iterations_median": float(np.median(iterations[WARM_UP_STEPS:])),
        "fallbacks": int(fallbacks),
        "positions": np.array(positions),
    }


def run(
    horizons=(10, 20, 30),
    obstacle_counts=(0, 20, 100),
    steps: int = 100,
    include_naive: bool = True,
    include_fatrop: bool = True,
    naive_steps: int = 25,
) -> dict:
    """Median / p95 step times of ours (and naive, FATROP) per horizon and obstacle count.

    Times are whole `step` calls (obstacle selection, warm-start shift and solve), measured
    in closed loop after the first few steps. The naive setup runs only the first
    `naive_steps` steps (its M = 100 solves take up to seconds); the trajectories are
    compared over those.
    """
    rows = []
    started = time.perf_counter()
    for horizon in horizons:
        for count in obstacle_counts:
            ours_config = NmpcConfig(horizon=horizon)
            ours = closed_loop(NmpcController(ours_config), count, steps)
            row = {"horizon": horizon, "obstacles": count, "ours": ours}
            if include_fatrop:
                fatrop_config = NmpcConfig(horizon=horizon, solver="fatrop")
                row["fatrop"] = closed_loop(NmpcController(fatrop_config), count, steps)
            if include_naive:
                naive_controller = NmpcController(naive_config(count, horizon=horizon))
                naive = closed_loop(naive_controller, count, min(steps, naive_steps))
                row["naive"] = naive
                row["speedup_median"] = naive["median_ms"] / ours["median_ms"]
                row["speedup_p95"] = naive["p95_ms"] / ours["p95_ms"]
                compared = len(naive["positions"])
                difference = ours["positions"][:compared] - naive["positions"]
                row["max_position_difference_m"] = float(np.max(np.hypot(*difference.T)))
            for result in (row["ours"], row.get("naive"), row.get("fatrop")):
                if result is not None:
                    result["travelled_m"] = float(result["positions"][-1, 0] - START[0])
                    del result["positions"]
            rows.append(row)
    return {
        "steps": steps,
        "naive_steps": min(steps, naive_steps) if include_naive else 0,
        "time_step": NmpcConfig().time_step,
        "row_width": ROW_WIDTH,
        "rows": rows,
        "bench_seconds": time.perf_counter() - started,
    }


def format_table(result: dict) -> str:
    """A markdown table of the bench result."""
    naive = any("naive" in row for row in result["rows"])
    fatrop = any("fatrop" in row for row in result["rows"])
    header = "| N | M | ours (IPOPT) median / p95 ms | iters | fallbacks |"
    rule = "|---|---|---|---|---|"
    if fatrop:
        header += " FATROP median / p95 ms | FATROP iters |"
        rule += "---|---|"
    if naive:
        header += " naive median / p95 ms | speed-up median / p95 | max position diff m |"
        rule += "---|---|---|"
    lines = [header, rule]
    for row in result["rows"]:
        ours = row["ours"]
        line = (
            f"| {row['horizon']} | {row['obstacles']} | {ours['median_ms']:.2f} / "
            f"{ours['p95_ms']:.2f} | {ours['iterations_median']:.0f} | {ours['fallbacks']} |"
        )
        if "fatrop" in row:
            other = row["fatrop"]
            line += (
                f" {other['median_ms']:.2f} / {other['p95_ms']:.2f} |"
                f" {other['iterations_median']:.0f} |"
            )
        if "naive" in row:
            other = row["naive"]
            line += (
                f" {other['median_ms']:.1f} / {other['p95_ms']:.1f} |"
                f" {row['speedup_median']:.1f}x / {row['speedup_p95']:.1f}x |"
                f" {row['max_position_difference_m']:.1e} |"
            )
        lines.append(line)
    lines.append(
        f"({result['steps']} closed-loop steps of {result['time_step']} s per cell "
        f"({result['naive_steps']} for naive), first {WARM_UP_STEPS} dropped; whole step() "
        f"times; row {result['row_width']} m with plant points and bushes; "
        f"bench {result['bench_seconds']:.0f} s)"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--steps", type=int, default=100,
                        help="closed-loop steps per cell (p95 needs enough of them)")
    parser.add_argument("--naive-steps", type=int, default=25)
    parser.add_argument("--horizons", type=int, nargs="+", default=[10, 20, 30])
    parser.add_argument("--obstacles", type=int, nargs="+", default=[0, 20, 100])
    parser.add_argument("--no-naive", action="store_true", help="skip the naive setup")
    parser.add_argument("--no-fatrop", action="store_true", help="skip the FATROP column")
    arguments = parser.parse_args(argv)
    result = run(
        tuple(arguments.horizons),
        tuple(arguments.obstacles),
        arguments.steps,
        include_naive=not arguments.no_naive,
        include_fatrop=not arguments.no_fatrop,
        naive_steps=arguments.naive_steps,
    )
    print(json.dumps(result, indent=2) if arguments.json else format_table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
