"""Pictures of an offline replay: how the lines and commands evolved, and one frame from above
(the paper's Figure 3: flattened points, fitted borders, free space, the NMPC's plan)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from vineyard_nav.core.row_fitting import RowFitterConfig

# Enough flattened points to show the rows; all of an 848x480 frame only slows the drawing.
MAX_DRAWN_POINTS = 20_000


def _column(records: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([np.nan if r.get(key) is None else float(r[key]) for r in records])


def plot_timeline(path: Path, records: list[dict[str, Any]], title: str) -> Path:
    """Border and lane intercepts, border angles and the commands, against time."""
    time = _column(records, "stamp")
    time = time - time[0]
    figure, (offsets, angles, commands) = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for side, colour in (("left", "#2f7f2f"), ("right", "#7f4f2f")):
        offsets.plot(time, _column(records, f"{side}_intercept"), color=colour,
                     label=f"{side} border")
        offsets.plot(time, _column(records, f"lane_{side}_intercept"), "--", color=colour,
                     lw=0.9, label=f"{side} lane line")
        angles.plot(time, np.degrees(np.arctan(_column(records, f"{side}_slope"))),
                    color=colour, label=f"{side} border")
    failed = np.array([r["status"] not in ("ok", "one_side_missing") for r in records])
    for axis in (offsets, angles, commands):
        for moment in time[failed]:
            axis.axvline(moment, color="#d62728", alpha=0.15, lw=2)
    offsets.set_ylabel("intercept at x = 0 [m]")
    offsets.legend(fontsize=8, ncol=4, loc="upper right")
    offsets.set_title(title + ("  (red: no lane)" if failed.any() else ""))
    angles.set_ylabel("border angle [deg]")
    angles.legend(fontsize=8, loc="upper right")
    commands.plot(time, _column(records, "v"), color="#1f5fbf", label="v [m/s]")
    commands.set_ylabel("v [m/s]")
    commands.ticklabel_format(axis="y", useOffset=False)
    commands.set_ylim(min(0.0, np.nanmin(_column(records, "v"))) - 0.05,
                      max(0.1, np.nanmax(_column(records, "v"))) * 1.15)
    turn = commands.twinx()
    turn.plot(time, _column(records, "omega"), color="#ff7f0e", label="omega [rad/s]")
    turn.set_ylabel("omega [rad/s]")
    turn.ticklabel_format(axis="y", useOffset=False)
    commands.set_xlabel("time since first frame [s]")
    lines = commands.get_lines() + turn.get_lines()
    commands.legend(lines, [line.get_label() for line in lines], fontsize=8, loc="upper right")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def plot_top_view(path: Path, snapshot, config: RowFitterConfig, title: str) -> Path:
    """One frame from above, rover at the origin looking up (x forward, y to the left)."""
    result = snapshot.result
    figure, axis = plt.subplots(figsize=(7, 8))
    grid = result.grid
    if grid is not None:
        extent = (grid.origin[1], grid.origin[1] + grid.occupied.shape[1] * grid.resolution,
                  grid.origin[0], grid.origin[0] + grid.occupied.shape[0] * grid.resolution)
        image = np.zeros((*grid.occupied.shape, 4))
        image[grid.free] = (0.55, 0.85, 0.55, 0.45)
        image[grid.occupied] = (0.35, 0.35, 0.35, 0.35)
        axis.imshow(image, origin="lower", extent=extent, interpolation="nearest", zorder=1)
    points = snapshot.points
    band = (points[:, 2] > config.z_min) & (points[:, 2] < config.z_max) & (
        points[:, 0] > config.x_min - 0.5) & (points[:, 0] < config.x_max + 0.5)
    shown = points[band]
    if len(shown) > MAX_DRAWN_POINTS:
        shown = shown[np.random.default_rng(0).choice(len(shown), MAX_DRAWN_POINTS,
                                                      replace=False)]
    axis.scatter(shown[:, 1], shown[:, 0], s=0.3, c="#404040", alpha=0.6, zorder=2,
                 label="points in the height band")
    x = np.linspace(config.x_min, config.x_max, 20)
    for line, style, label in ((result.left_border, "-", "borders"),
                               (result.right_border, "-", None)):
        if line is not None:
            axis.plot(line.y_at(x), x, style, color="#2f7f2f", lw=2.2, label=label, zorder=4)
    if result.lane is not None:
        for line, label in ((result.lane.left, "lane (after margin)"), (result.lane.right, None)):
            axis.plot(line.y_at(x), x, "--", color="#1f5fbf", lw=1.4, label=label, zorder=4)
    if result.status.has_lane and len(result.obstacle_points):
        obstacles = result.obstacle_points
        axis.scatter(obstacles[:, 1], obstacles[:, 0], s=10, c="#d62728", marker="x",
                     label="obstacle points", zorder=5)
    if snapshot.trajectory is not None:
        plan = snapshot.trajectory
        axis.plot(plan[:, 1], plan[:, 0], "o-", color="#ff7f0e", ms=2.5, lw=1.5,
                  label="NMPC plan", zorder=6)
    axis.add_patch(plt.Rectangle((-0.215, -0.254), 0.43, 0.508, fill=False, lw=1.2,
                                 color="black", zorder=6))
    axis.set_xlim(config.lateral_half_range, -config.lateral_half_range)
    axis.set_ylim(min(config.x_min, -0.4), config.x_max)
    axis.set_aspect("equal")
    axis.set_xlabel("y [m] (left is left)")
    axis.set_ylabel("x [m] (forward)")
    width = f", row width {result.row_width:.2f} m" if result.row_width else ""
    axis.set_title(f"{title}\nframe {snapshot.index}: {result.status.value}{width}", fontsize=9)
    axis.legend(fontsize=7, loc="lower right", markerscale=2)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path

