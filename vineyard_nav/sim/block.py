"""The block layout: plant rows on both sides of several lanes, each row its own length.

A multi-row mission drives down lane 0, turns in the headland and comes back up a
neighbouring lane, so the ground truth has to know every lane: its centre line, where its rows
start and end, and which plant rows bound it. Lanes are parallel offsets of the start lane's
centre line (lane j at j row spacings, +j to the left), so curved blocks stay curved.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vineyard_nav.sim.centerline import Polyline
from vineyard_nav.sim.scenario import Scenario


def row_lateral(row: int, spacing: float) -> float:
    """Offset of plant row `row` from the start lane's centre line (positive to the left)."""
    return (row - 0.5 if row > 0 else row + 0.5) * spacing


def lane_rows(lane: int) -> tuple[int, int]:
    """(right, left) plant rows bounding a lane: lane 0 lies between rows -1 and +1, lane 1
    between +1 and +2, lane -1 between -2 and -1."""
    if lane > 0:
        return lane, lane + 1
    if lane < 0:
        return lane - 1, lane
    return -1, 1


@dataclass(frozen=True, eq=False)
class BlockLane:
    """One lane of the block. start and end are arc lengths along its own centre line (zero
    level with the first plants): where its rows begin and where the longer of them ends."""

    index: int
    centre_line: Polyline
    right_row: int
    left_row: int
    start: float
    end: float

    @property
    def start_point(self) -> np.ndarray:
        return self.centre_line.point_at(self.start)

    @property
    def end_point(self) -> np.ndarray:
        return self.centre_line.point_at(self.end)

    @property
    def rows(self) -> tuple[int, int]:
        return self.right_row, self.left_row


@dataclass(frozen=True, eq=False)
class BlockLayout:
    """Rows (polylines keyed by row index), where each row ends along the start lane's
    centre line, and the lanes between them."""

    rows: dict[int, Polyline]
    row_ends: dict[int, float]
    lanes: dict[int, BlockLane]

    @property
    def far_end(self) -> float:
        """Centre-line arc length of the furthest row end (the headland begins past it)."""
        return max(self.row_ends.values())


def arc_length_on(line: Polyline, centre: Polyline, along: float) -> float:
    """Arc length along an offset of the centre line level with centre arc length `along`
    (the offset keeps the centre's samples, so the two arc lengths map point by point)."""
    if line is centre:
        return along
    return float(np.interp(along, centre.arc_length, line.arc_length))


def row_end_offsets(scenario: Scenario, rows: list[int], rng: np.random.Generator
                    ) -> dict[int, float]:
    """How far each row's far end lies past row.length: jittered, then the explicit ones.
    Nothing is drawn without jitter, so a block without it builds the same rows as before."""
    block = scenario.block
    offsets = dict.fromkeys(rows, 0.0)
    if block.row_length_jitter > 0.0:
        draws = rng.uniform(-block.row_length_jitter, block.row_length_jitter, len(rows))
        offsets = {row: float(draw) for row, draw in zip(sorted(rows), draws, strict=True)}
    offsets.update(dict(block.row_end_offsets))
    return offsets


def side_ground(scenario: Scenario, margin: float) -> float:
    """Open ground [m] beside the outer rows: `margin` beside a single row. A block of lanes
    gets the headland's depth on top: the headland runs round the block, and a turn that
    looks for a lane past the last row (a missing lane, a row_skip off the block) must see
    ground there, not the end of the world, so it is judged on its search, not on a blind
    sensor."""
    block = scenario.block
    if block.lanes_left == 0 and block.lanes_right == 0:
        return margin
    return margin + scenario.headland.depth


def block_layout(scenario: Scenario, centre: Polyline, rng: np.random.Generator) -> BlockLayout:
    settings, block = scenario.row, scenario.block
    right, left = block.rows_on_sides(settings.rows_per_side)
    rows: dict[int, Polyline] = {}
    for k in range(1, max(right, left) + 1):
        if k <= left:
            rows[k] = centre.offset(row_lateral(k, settings.spacing))
        if k <= right:
            rows[-k] = centre.offset(row_lateral(-k, settings.spacing))
    offsets = row_end_offsets(scenario, list(rows), rng)
    row_ends = {row: settings.length + offsets[row] for row in rows}
    lanes = {}
    for index in range(-block.lanes_right, block.lanes_left + 1):
        line = centre if index == 0 else centre.offset(index * settings.spacing)
        right_row, left_row = lane_rows(index)
        end = max(row_ends[right_row], row_ends[left_row])
        lanes[index] = BlockLane(index, line, right_row, left_row, 0.0,
                                 arc_length_on(line, centre, end))
    return BlockLayout(rows, row_ends, lanes)
