"""Pictures of a run people would rather look at than read: where the rover went, and how
far from the reference it was along the row."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from vineyard_nav.core.metrics import RunLog


def plot_run(path: Path, world, log: RunLog, title: str,
             metrics: dict[str, float] | None = None) -> Path:
    """Top view (plants, reference, trajectory, obstacles, targets) over offset vs distance."""
    figure, (top, offsets) = plt.subplots(
        2, 1, figsize=(11, 7.5), gridspec_kw={"height_ratios": [2.2, 1]})
    plants = np.array([(p.x, p.y) for p in world.plants]) if world.plants else np.zeros((0, 2))
    if len(plants):
        top.scatter(plants[:, 0], plants[:, 1], s=22, c="#3f7f2f", marker="o", label="vines",
                    zorder=2)
    for row in world.row_lines.values():
        points = row.point_at(np.linspace(row.start, row.end, 200))
        top.plot(points[:, 0], points[:, 1], color="#9bbf8a", lw=0.8, zorder=1)
    reference = world.lane_centre_line(world.lane_mode)
    points = reference.point_at(np.linspace(reference.start, reference.end, 300))
    top.plot(points[:, 0], points[:, 1], "--", color="#555555", lw=1.2, label="reference")
    for placed, colour, name in [(o, "#d62728", "obstacle") for o in world.obstacles] + [
            (t, "#ff7f0e", "target") for t in world.targets]:
        centre = placed.centre
        top.scatter([centre[0]], [centre[1]], s=90, c=colour, marker="s", label=name, zorder=4)
    top.plot(log.x, log.y, color="#1f5fbf", lw=2.0, label="rover", zorder=3)
    if log.collided:
        top.scatter([log.x[-1]], [log.y[-1]], s=160, c="red", marker="x", label="collision",
                    zorder=5)
    top.scatter([log.goal[0]], [log.goal[1]], s=120, c="black", marker="*", label="goal")
    # Frame the row and the run, not the whole ground mesh the row lines extend over.
    extent = np.concatenate([plants, np.column_stack([log.x, log.y]),
                             np.array([log.goal])]) if len(plants) else np.column_stack(
        [log.x, log.y])
    low, high = extent.min(axis=0) - 1.0, extent.max(axis=0) + 1.0
    top.set_xlim(low[0], high[0])
    top.set_ylim(low[1], high[1])
    top.set_aspect("equal", adjustable="box")
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    handles, labels = top.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    top.legend(unique.values(), unique.keys(), loc="upper left", fontsize=8, ncol=4)
    top.set_title(title)
    offsets.axhline(0.0, color="#555555", lw=0.8)
    offsets.plot(log.progress, log.paper_offset, color="#1f5fbf", lw=1.5,
                 label="offset to reference (paper)")
    offsets.plot(log.progress, log.perpendicular_offset, color="#7fbfff", lw=1.0, ls=":",
                 label="perpendicular offset")
    offsets.set_xlabel("distance along the row [m]")
    offsets.set_ylabel("lateral offset [m]")
    offsets.legend(loc="upper right", fontsize=8)
    if metrics:
        text = "  ".join(f"{k} {metrics[k]:.3f}" for k in ("mae", "v_avg", "omega_std")
                         if k in metrics)
        offsets.set_title(text, fontsize=9)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
