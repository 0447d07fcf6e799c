"""A look at what a world family draws: top views and start-pose camera frames of a few seeds.

Ranges on paper hide what a family really produces; one figure per family (plan view of the
collision shapes and the lane above, the camera's colour image from the start pose below)
shows at a glance whether the drawn worlds look like vineyards and leave a drivable lane.
Rendered with matplotlib's Agg backend, so it runs headless:

    from vineyard_nav.sim.family_preview import preview_family
    preview_family("winter", range(4), "winter.png")
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Polygon

from vineyard_nav.sim.families import draw_scenario
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.sim.world import VineyardWorld

BOX_COLOURS = {"canopy": "#4d8c32", "cordon": "#6e4b32", "target": "#c8281e"}
CIRCLE_COLOURS = {"trunk": "#5f4632", "post": "#8c7a64"}


def preview_family(family: str, seeds: Iterable[int], path: str | Path) -> Path:
    """Write one figure: a column per seed, the plan view above its start-pose frame."""
    seeds = list(seeds)
    figure, axes = plt.subplots(2, len(seeds), figsize=(4.2 * len(seeds), 7.0), squeeze=False)
    for column, seed in enumerate(seeds):
        simulation = Simulation.from_scenario(draw_scenario(family, seed))
        _plan_view(axes[0][column], simulation.world)
        frame = simulation.capture(with_images=True)
        axes[1][column].imshow(frame.colour_image)
        axes[1][column].set_axis_off()
        scenario = simulation.world.scenario
        axes[0][column].set_title(f"{scenario.name}\n{_summary(scenario.description)}",
                                  fontsize=7)
    figure.tight_layout()
    path = Path(path)
    figure.savefig(path, dpi=80)
    plt.close(figure)
    return path


def _summary(description: str, width: int = 60) -> str:
    """The description without the family name, wrapped to a few short lines."""
    words = description.split(": ", 1)[-1].split()
    lines, line = [], ""
    for word in words:
        if len(line) + len(word) + 1 > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return "\n".join([*lines, line][:4])


def _plan_view(axis: Axes, world: VineyardWorld) -> None:
    shapes = world.collision
    for centre, half, yaw, shape in zip(shapes.box_centres, shapes.box_half_extents,
                                        shapes.box_yaws, shapes.box_shapes, strict=True):
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
        rotation = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        axis.add_patch(Polygon(corners @ rotation.T + centre, closed=True, linewidth=0,
                               color=BOX_COLOURS.get(shape.kind, "#888888"), alpha=0.6))
    for kind, colour in CIRCLE_COLOURS.items():
        chosen = [index for index, shape in enumerate(shapes.circle_shapes) if shape.kind == kind]
        if chosen:
            axis.scatter(*shapes.circle_centres[chosen].T, s=4, color=colour, zorder=3)
    along = np.linspace(-1.0, world.row_length + 1.0, 200)
    lane = world.lane_centre_line().point_at(along)
    axis.plot(lane[:, 0], lane[:, 1], color="#1e46c8", linewidth=0.8)
    start = world.start_pose()
    axis.arrow(start.x, start.y, 0.8 * np.cos(start.yaw), 0.8 * np.sin(start.yaw),
               width=0.08, color="#1e46c8", zorder=4)
    axis.set_aspect("equal")
    axis.tick_params(labelsize=6)
