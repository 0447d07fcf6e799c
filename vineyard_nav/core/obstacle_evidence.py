"""Evidence for obstacle points before they reach the NMPC: persistence, or standing tall.

A single frame's obstacle points include grass tips, a noisy depth return and a cane swinging
into the row; each one the NMPC keeps R from throws the rover across the lane, and beside a
gap in the row it turns into the gap. The collision guard stops the rover at once for
anything real in its path, so the planner can afford to wait for evidence:

- persistence: a cell of the obstacle grid enters once it (or a neighbouring cell, for the
  quantisation and odometry error) was occupied in `confirm_frames` of the last
  `history_frames` frames, the cells moved with the rover's motion between frames;
- standing tall: a cluster of this frame that reaches from near the ground up to
  `standing_height` (a box, a post, a person's legs) enters at once, as does any cluster of
  at least `large_cells` cells (a wall of obstacle no grass tip makes).

A confirmed cell seen in no points this frame keeps its last point until its evidence runs
out, so the NMPC's obstacle set does not flicker with every missed return.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from vineyard_nav.core.pose import to_frame
from vineyard_nav.core.row_fitting import RowFitResult
from vineyard_nav.core.settings import check_settings, setting

# Lateral cell index range packed into one integer key; 2^20 cells is far beyond any view.
_KEY_SPAN = 1 << 20
# An earlier cell's point continues a fresh cell within this many cell sizes of its centre.
MATCH_REACH = 0.75


@dataclass(frozen=True, slots=True)
class ObstacleEvidenceConfig:
    """How much evidence an obstacle point needs before the NMPC keeps R from it."""

    enabled: bool = setting(
        True, "Hold back obstacle points without evidence (persistence over frames, or a "
        "cluster standing on the ground); off passes every frame's points on at once.")
    cell_size: float = setting(
        0.1, "Side [m] of the obstacle grid cells evidence is counted in: coarser than the "
        "voxels so an object's points land in the same cells frame after frame.",
        minimum=0.02, maximum=1.0)
    history_frames: int = setting(
        5, "n: frames of history per cell (at 15 Hz, a third of a second).",
        minimum=1, maximum=30)
    confirm_frames: int = setting(
        3, "k: a cell enters once occupied in this many of the last n frames: a grass tip "
        "or a noisy return lasts one frame, a box every frame.", minimum=1, maximum=30)
    standing_height: float = setting(
        0.3, "A cluster reaching from below ground_reach up to this height [m] stands on the "
        "ground (a box, a post, legs) and enters at once; grass tips stay below it.",
        minimum=0.0, maximum=3.0)
    ground_reach: float = setting(
        0.3, "Height [m] a cluster's lowest point must be under to stand on the ground: a "
        "cane hanging from the canopy does not reach down and waits for persistence.",
        minimum=0.0, maximum=3.0)
    large_cells: int = setting(
        8, "A cluster of at least this many cells (8 of 0.1 m: 0.08 m^2) enters at once "
        "whatever its height.", minimum=1, maximum=10_000)

    def validate(self) -> None:
        """Raise ValueError naming the first field outside its setting."""
        check_settings(self)
        if self.confirm_frames > self.history_frames:
            raise ValueError(f"confirm_frames must be <= history_frames ({self.history_frames})")


class ObstacleEvidence:
    """Obstacle cells of recent frames with their occupancy history, in the latest rover frame."""

    def __init__(self, config: ObstacleEvidenceConfig | None = None) -> None:
        self.config = config or ObstacleEvidenceConfig()
        self.config.validate()
        self.reset()

    def reset(self) -> None:
        self.points = np.zeros((0, 3))  # each cell's last observed point, moved with the rover
        self.history = np.zeros(0, dtype=np.int64)  # its occupancy, bit 0: the latest frame

    def update(self, observed: np.ndarray, motion: tuple[float, float, float] | None
               ) -> np.ndarray:
        """The frame's (M, 3) obstacle points that have evidence, and confirmed cells' last
        points where this frame saw nothing. motion: the rover's pose now in its frame at
        the previous update, or None when unknown (the history is cleared)."""
        observed = np.asarray(observed, float).reshape(-1, 3)
        if not self.config.enabled:
            self.reset()
            return observed
        if motion is None:
            self.reset()
        size = self.config.cell_size
        moved = to_frame(self.points, motion) if len(self.points) else self.points
        cells = np.floor(observed[:, :2] / size).astype(np.int64)
        keys, inverse = np.unique(_keys(cells), return_inverse=True)
        inverse = inverse.reshape(-1)
        centres = (np.column_stack([keys // _KEY_SPAN, keys % _KEY_SPAN - _KEY_SPAN // 2])
                   + 0.5) * size
        earlier, claimed = _earlier_history(centres, moved[:, :2], self.history,
                                            MATCH_REACH * size)
        mask = (1 << self.config.history_frames) - 1
        fresh_history = ((earlier << 1) | 1) & mask
        old_history = (self.history << 1) & mask
        kept = ~claimed & (old_history != 0)
        confirmed = _popcount(fresh_history) >= self.config.confirm_frames
        confirmed |= _standing(np.floor(centres / size).astype(np.int64), observed, inverse,
                               self.config)
        self.points = np.concatenate([_cell_points(observed, inverse, len(keys)), moved[kept]])
        self.history = np.concatenate([fresh_history, old_history[kept]])
        held = _popcount(old_history[kept]) >= self.config.confirm_frames
        return np.concatenate([observed[confirmed[inverse]], moved[kept][held]])

    def confirmed(self, result: RowFitResult, motion: tuple[float, float, float] | None
                  ) -> RowFitResult:
        """A frame's result with only the obstacle points that have evidence.

        A frame without a lane ages the history without adding to it (its voxels are not
        obstacles) and is returned as it was.
        """
        has_lane = result.status.has_lane
        points = self.update(result.obstacle_points if has_lane else np.zeros((0, 3)), motion)
        if not has_lane:
            return result
        counts = {**result.stage_counts,
                  "unconfirmed_obstacles": max(len(result.obstacle_points) - len(points), 0)}
        return replace(result, obstacle_points=points, stage_counts=counts)


def _keys(cells: np.ndarray) -> np.ndarray:
    return cells[:, 0] * _KEY_SPAN + (cells[:, 1] + _KEY_SPAN // 2)


def _earlier_history(centres: np.ndarray, previous: np.ndarray, history: np.ndarray,
                     reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Per fresh cell, the OR of the histories of earlier cells whose point, moved into this
    frame, lies within `reach` of its centre (a cell and a margin for the voxel grid and
    odometry error, not the 3x3 neighbourhood: evidence would otherwise drift from cell
    to cell with random grass tips); and which earlier cells were so claimed."""
    earlier = np.zeros(len(centres), dtype=np.int64)
    claimed = np.zeros(len(previous), dtype=bool)
    if not len(centres) or not len(previous):
        return earlier, claimed
    near = np.abs(centres[:, None, :] - previous[None, :, :]).max(axis=2) <= reach
    for index in np.flatnonzero(near.any(axis=1)):
        earlier[index] = np.bitwise_or.reduce(history[near[index]])
    return earlier, near.any(axis=0)


def _popcount(values: np.ndarray) -> np.ndarray:
    count = np.zeros(len(values), dtype=np.int64)
    values = values.copy()
    while np.any(values):
        count += values & 1
        values >>= 1
    return count


def _cell_points(points: np.ndarray, inverse: np.ndarray, cells: int) -> np.ndarray:
    """One point per cell: its highest, the one the NMPC and a later frame care about."""
    representative = np.zeros((cells, 3))
    if not cells:
        return representative
    order = np.argsort(points[:, 2])
    representative[inverse[order]] = points[order]
    return representative


def _standing(cells: np.ndarray, points: np.ndarray, inverse: np.ndarray,
              config: ObstacleEvidenceConfig) -> np.ndarray:
    """Per fresh cell: does its cluster (8-connected cells) stand tall or cover many cells?"""
    if not len(cells):
        return np.zeros(0, dtype=bool)
    labels = _clusters(cells)
    lowest = np.full(len(cells), np.inf)
    highest = np.full(len(cells), -np.inf)
    np.minimum.at(lowest, labels[inverse], points[:, 2])
    np.maximum.at(highest, labels[inverse], points[:, 2])
    sizes = np.bincount(labels, minlength=len(cells))
    standing = (lowest <= config.ground_reach) & (highest >= config.standing_height)
    return (standing | (sizes >= config.large_cells))[labels]


def _clusters(cells: np.ndarray) -> np.ndarray:
    """Labels of 8-connected clusters of integer cells (the smallest member index)."""
    touching = np.abs(cells[:, None, :] - cells[None, :, :]).max(axis=2) <= 1
    labels = np.arange(len(cells))
    while True:
        spread = np.where(touching, labels[None, :], len(cells)).min(axis=1)
        spread = spread[spread]  # jump along chains: a long row of cells settles quickly
        if np.array_equal(spread, labels):
            return labels
        labels = spread
