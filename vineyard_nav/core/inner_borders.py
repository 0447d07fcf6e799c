"""The shared 2D stages of the row fitter: from surviving voxels to borders, status and lane.

Both pipelines of core.row_fitting (the fast one and the paper's literal order) hand their
surviving voxel centres here: the empty-view test (f_points), the projection to a 2D grid,
the inner borders per x slice, robust least squares lines (bent into shared parabolas on a
curved row), the row status, the safety margin R and the lane, and the obstacle points
inside the corridor between the borders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from vineyard_nav.core.geometry import (
    Lane,
    Line,
    RowStatus,
    apply_safety_margin,
    lane_for_mode,
    middle_line,
)
from vineyard_nav.core.occupancy import (
    BorderCandidates,
    BorderFit,
    OccupancyGrid,
    dominant_direction,
    gather_inner_borders,
    project_to_grid,
    row_direction,
    tall_columns,
)
from vineyard_nav.core.occupancy import fit_border as _fit_border
from vineyard_nav.core.row_curvature import (
    Parabola,
    ParallelBorders,
    corridor_depth,
    fit_parallel_borders,
)
from vineyard_nav.core.row_fitter_config import RowFitterConfig
from vineyard_nav.core.visibility import ViewCheck
from vineyard_nav.core.voxel_filter import GroundPlane, StageTimer

# A two-sided fit this many times the remembered row width has taken the next row, seen
# through a gap in the near one, for a border: the next row's inner edge lies a whole row
# spacing (the width plus a canopy) beyond the near row's, so such a fit is over twice as
# wide, while a row's own width changes by far less along one row.
WIDTH_JUMP = 1.5


@dataclass(frozen=True, slots=True)
class RowFitResult:
    """Everything one frame produced, in the (levelled) rover frame.

    With ground levelling on, coordinates are in base_link rotated onto the fitted ground
    (levelling_matrix maps base_link into it): x, y are the ground-plane positions the rover
    drives over and z is height above ground. It equals base_link when the rover is level.
    """

    status: RowStatus
    left_border: Line | None = None
    right_border: Line | None = None
    lane: Lane | None = None
    obstacle_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    stage_counts: dict[str, int] = field(default_factory=dict)
    stage_times: dict[str, float] = field(default_factory=dict)
    grid: OccupancyGrid | None = None
    left_border_cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    right_border_cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    synthesised_side: str | None = None
    row_direction: float | None = None
    view_fraction: float = 0.0
    ground: GroundPlane | None = None
    levelling_matrix: np.ndarray = field(default_factory=lambda: np.eye(4))
    row_width: float | None = None
    # c of the parallel parabolas the lines are tangents of (None: straight fits): the bend
    # this frame measured, for a consumer that bends the lane without waiting for the rover
    # to drive through it.
    row_bend: float | None = None
    view: ViewCheck | None = None  # the blind-view test's verdict and counts

    def direction_borders(self, width: float) -> Lane | None:
        """Both borders, the missing one synthesised `width` away, or None without a line.

        A near-perpendicular frame often fits one border only; its direction is still the
        only hint a fallback without any earlier trusted frame has of where the row runs.
        """
        left, right = self.left_border, self.right_border
        if left is None and right is None:
            return None
        return Lane(left or right.shifted(width), right or left.shifted(-width))

    @property
    def seen_extent(self) -> tuple[float, float] | None:
        """Nearest and farthest x of the border cells: the stretch of row the lines rest on.

        Near the end of a row only the last few plants are left in view; lines fitted to
        them are short-based and swing, and a consumer should trust them less.
        """
        cells = [c for c in (self.left_border_cells, self.right_border_cells) if len(c)]
        if not cells:
            return None
        xs = np.concatenate([c[:, 0] for c in cells])
        return float(xs.min()), float(xs.max())


@dataclass(frozen=True, slots=True)
class _Levelling:
    """The ground plane found (or None), its levelling, and the transform it is folded into."""

    ground: GroundPlane | None
    levelling: np.ndarray
    transform: np.ndarray


# Shared 2D stages ----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class _Survivors:
    """What the 3D stages of either pipeline hand to the shared 2D stages."""

    centres: np.ndarray
    view_fraction: float
    counts: dict[str, int]
    level: _Levelling
    occupied: np.ndarray | None = None

    def result(self, status: RowStatus, **values) -> RowFitResult:
        """A result with this frame's bookkeeping; without borders every voxel is an obstacle."""
        values.setdefault("obstacle_points", self.centres.T.copy())
        return RowFitResult(status, stage_counts=self.counts, view_fraction=self.view_fraction,
                            ground=self.level.ground, levelling_matrix=self.level.levelling,
                            **values)


@dataclass(frozen=True, slots=True)
class _Sides:
    left: BorderFit | None
    right: BorderFit | None
    gathered: BorderCandidates
    candidates: tuple[int, int]
    curves: ParallelBorders | None = None

    @property
    def fitted(self) -> int:
        return (self.left is not None) + (self.right is not None)


def _fit_rows(frame: _Survivors, config: RowFitterConfig, timer: StageTimer,
              remembered_width: float | None) -> RowFitResult:
    """Empty-view test, grid, borders, lines, status and lane: shared by both pipelines."""
    result = _rows(frame, config, timer, remembered_width)
    timer.lap("lines")
    return replace(result, stage_times=timer.total())


def _rows(frame: _Survivors, config: RowFitterConfig, timer: StageTimer,
          remembered_width: float | None) -> RowFitResult:
    origin = (config.x_min, -config.lateral_half_range)
    occupied = frame.occupied
    if occupied is None:
        occupied = project_to_grid(frame.centres, origin, config.grid_resolution,
                                   config.grid_shape)
    grid = OccupancyGrid(occupied, np.zeros_like(occupied), origin, config.grid_resolution)
    cells = grid.occupied_cells()
    frame.counts["occupied_cells"] = len(cells)
    # f_points alone empties views that still hold both rows: leafless winter vines (trunks,
    # a cordon and posts over mostly ground), a low camera pitched down over a wide lane or
    # a pergola's, the last metres of a row. Such a view is empty only when the borders do
    # not both fit either; a real row end or open field fits at most one.
    sparse = frame.view_fraction < config.min_point_fraction
    if frame.counts["valid"] == 0 or (sparse and len(cells) < config.min_border_cells):
        timer.lap("grid")
        return frame.result(RowStatus.EMPTY_VIEW, grid=grid)
    if len(cells) < config.min_border_cells:
        timer.lap("grid")
        return frame.result(RowStatus.NO_ROW, grid=grid)
    bin_width = 2.0 * config.grid_resolution
    direction = row_direction(cells, math.radians(config.max_line_angle_deg),
                              config.direction_step_deg, bin_width)
    timer.lap("grid")
    width = remembered_width or config.nominal_row_width
    borders = occupied & tall_columns(frame.centres, origin, config.grid_resolution,
                                      config.grid_shape, config.border_min_height)
    sides = _gather_and_fit(borders, origin, config, direction, width, remembered_width)
    timer.lap("borders")
    frame.counts["left_candidates"], frame.counts["right_candidates"] = sides.candidates
    grid = OccupancyGrid(occupied, sides.gathered.free(), origin, config.grid_resolution)
    if not sides.fitted:
        direction = dominant_direction(cells, config.direction_step_deg, bin_width)
    result = _classify(frame, sides, direction, width, config, grid)
    if sparse and result.status is not RowStatus.OK:
        return frame.result(RowStatus.EMPTY_VIEW, grid=grid)
    return result


def _gather_and_fit(occupied: np.ndarray, origin: tuple[float, float],
                    config: RowFitterConfig, direction: float, width: float,
                    remembered_width: float | None = None) -> _Sides:
    """Two passes: from a centre line through the rover along the row direction, then from
    the middle of what the first pass fitted (skipped when it would find the same cells);
    with curved borders, a third from the middle of the curves the straight fits seed.
    Each pass is held to the remembered width (see _within_width) before its middle seeds
    the next: the middle of a border on the next row lies beyond the near row's plants."""
    sides = _within_width(_fit_sides(occupied, origin, config, Line(math.tan(direction), 0.0)),
                          config, remembered_width)
    centre = _centre_from(sides, width)
    if centre is not None and not sides.gathered.same_for(centre):
        second = _within_width(_fit_sides(occupied, origin, config, centre), config,
                               remembered_width)
        if second.fitted >= sides.fitted:
            sides = second
    sides = _consistent(sides, config)
    if config.curved_borders and sides.fitted:
        return _curved(occupied, origin, config, sides, width)
    return sides


def _curved(occupied: np.ndarray, origin: tuple[float, float], config: RowFitterConfig,
            sides: _Sides, width: float) -> _Sides:
    """The straight fits bent: a shared parabola fit on their candidates, then once more on
    the candidates gathered along the curved middle (a straight centre line leaves a tight
    bend's lane a few metres ahead and walks into the plants)."""
    settings = config.curve_settings
    seeds = _seeds(sides.left.line if sides.left else None,
                   sides.right.line if sides.right else None, width)
    curves = fit_parallel_borders(sides.gathered.left, sides.gathered.right, seeds, settings)
    if curves is None:
        return sides
    centre = _curve_centre(curves, width)
    gathered = sides.gathered
    if not gathered.same_for(centre):
        gathered = gather_inner_borders(occupied, origin, config.grid_resolution, centre)
        again = fit_parallel_borders(gathered.left, gathered.right,
                                     _seeds(curves.left, curves.right, width), settings)
        if again is None or again.fitted < curves.fitted:
            gathered = sides.gathered
        else:
            curves = again
    if curves.left is not None and curves.right is not None and (
            curves.left.offset - curves.right.offset < config.min_lane_width):
        return sides  # crossed curves: keep the straight verdict
    if _border_sagitta(curves) < config.min_row_sagitta:
        return sides  # no measurable bend: the straight fits, unbiased by a shared shape
    return _Sides(_tangent_fit(curves.left, curves.left_cells, config),
                  _tangent_fit(curves.right, curves.right_cells, config),
                  gathered, sides.candidates, curves)


def _border_sagitta(curves: ParallelBorders) -> float:
    """The bend's offset from its chord along the longest single border seen [m].

    A bend is measured along a border that runs over it. Where the plants of one side are
    seen only near and the other side's only far (gaps on both sides), the shared parabola
    is fixed by two short stretches of row that do not overlap: any small disagreement of
    their directions becomes a bend, whose sagitta over the whole stretch both sides span
    looks like a tight real curve, and its tangent swings the lane 25 degrees.
    """
    curve = curves.left if curves.left is not None else curves.right
    longest = max((float(np.ptp(cells[:, 0])) for cells in
                   (curves.left_cells, curves.right_cells) if len(cells)), default=0.0)
    return 0.0 if curve is None else abs(curve.bend) * longest**2 / 4.0


def _seeds(left, right, width: float) -> tuple[Parabola | None, Parabola | None]:
    """Parabolas to start each side's band from; a missing side from the other one."""
    left = Parabola.of_line(left) if isinstance(left, Line) else left
    right = Parabola.of_line(right) if isinstance(right, Line) else right
    if left is None and right is not None:
        left = right.shifted(width)
    elif right is None and left is not None:
        right = left.shifted(-width)
    return left, right


def _curve_centre(curves: ParallelBorders, width: float) -> Parabola:
    if curves.left is not None and curves.right is not None:
        return Parabola(0.5 * (curves.left.offset + curves.right.offset), curves.left.slope,
                        curves.left.bend)
    if curves.left is not None:
        return curves.left.shifted(-0.5 * width)
    return curves.right.shifted(0.5 * width)


def _tangent_fit(curve: Parabola | None, cells: np.ndarray,
                 config: RowFitterConfig) -> BorderFit | None:
    return None if curve is None else BorderFit(curve.tangent(config.tangent_distance), cells)


def _fit_sides(occupied: np.ndarray, origin: tuple[float, float], config: RowFitterConfig,
               centre: Line) -> _Sides:
    gathered = gather_inner_borders(occupied, origin, config.grid_resolution, centre)
    left, right = gathered.left, gathered.right

    def fit(cells: np.ndarray) -> BorderFit | None:
        return _fit_border(cells, centre.slope, config.border_tolerance,
                           config.min_border_cells, config.min_border_extent)

    return _Sides(fit(left), fit(right), gathered, (len(left), len(right)))


def _within_width(sides: _Sides, config: RowFitterConfig,
                  remembered_width: float | None) -> _Sides:
    """The near row back as a border when a gap in it let the fit take the next row.

    Through a gap of a few plants, most slices of that side see the next row out, and its
    band outnumbers the near row's last plants. A two-sided fit more than WIDTH_JUMP times
    the remembered width is such a fit; its border farther from the rover (which drives
    between its two borders) is the wrong one, and lies more than a width from the rover.
    It is fitted again on the candidates near where the remembered width puts it, parallel
    to the other border, or dropped (the lane is then synthesised from the other side, as
    for a missing side). A border within a width of the rover means the width itself was
    remembered wrong (a narrower block before), and the fit stands.
    """
    if remembered_width is None or sides.left is None or sides.right is None:
        return sides
    left, right = sides.left.line, sides.right.line
    x_middle = 0.5 * (config.x_min + config.x_max)
    if _perpendicular_width(left, right, x_middle) <= WIDTH_JUMP * remembered_width:
        return sides
    farther = max(abs(left.y_at(0.0)), abs(right.y_at(0.0)))
    if farther <= remembered_width:
        return sides
    if abs(left.y_at(0.0)) >= abs(right.y_at(0.0)):
        near = _near_band(sides.gathered.left, right.shifted(remembered_width),
                          remembered_width, config)
        return replace(sides, left=near)
    near = _near_band(sides.gathered.right, left.shifted(-remembered_width),
                      remembered_width, config)
    return replace(sides, right=near)


def _near_band(cells: np.ndarray, expected: Line, remembered_width: float,
               config: RowFitterConfig) -> BorderFit | None:
    """A border parallel to `expected` on the candidates within half a width of it.

    The next row's cells lie a row spacing (more than a width) out, so half a width keeps
    them out whatever the rover's place in the lane; the slope is the other border's, which
    rests on a whole side of row while the near band is often one or two plants.
    """
    if len(cells) == 0:
        return None
    offsets = expected.signed_distance(cells[:, 0], cells[:, 1])
    band = np.abs(offsets) <= 0.5 * remembered_width
    if np.count_nonzero(band) < config.min_border_cells:
        return None
    inliers = band & (np.abs(offsets - np.median(offsets[band])) <= config.border_tolerance)
    if np.count_nonzero(inliers) < config.min_border_cells:
        return None
    return BorderFit(expected.shifted(float(np.mean(offsets[inliers]))), cells[inliers])


def _centre_from(sides: _Sides, width: float) -> Line | None:
    """A better lane-centre estimate for a second gathering pass, from the first pass."""
    if sides.left is not None and sides.right is not None:
        return middle_line(sides.left.line, sides.right.line)
    if sides.left is not None:
        return sides.left.line.shifted(-0.5 * width)
    if sides.right is not None:
        return sides.right.line.shifted(0.5 * width)
    return None


def _consistent(sides: _Sides, config: RowFitterConfig) -> _Sides:
    """Drop the weaker side when the two lines cross or swap inside the region of interest."""
    if sides.left is None or sides.right is None:
        return sides
    ends = np.array([config.x_min, config.x_max])
    if np.all(sides.left.line.y_at(ends) > sides.right.line.y_at(ends)):
        return sides
    if len(sides.left.cells) >= len(sides.right.cells):
        return _Sides(sides.left, None, sides.gathered, sides.candidates)
    return _Sides(None, sides.right, sides.gathered, sides.candidates)


def _classify(frame: _Survivors, sides: _Sides, direction: float, width: float,
              config: RowFitterConfig, grid: OccupancyGrid) -> RowFitResult:
    """Status, synthesised side, lane after the margin, and obstacle points of one frame.

    direction is the sharpest direction of the occupied cells: within range when a side
    fitted, over all angles otherwise (a wall across the view is NEAR_PERPENDICULAR).
    """
    left = sides.left.line if sides.left is not None else None
    right = sides.right.line if sides.right is not None else None
    empty = np.zeros((0, 2))
    cells = {"left_border_cells": sides.left.cells if sides.left is not None else empty,
             "right_border_cells": sides.right.cells if sides.right is not None else empty}
    frame.counts["left_border_cells"] = len(cells["left_border_cells"])
    frame.counts["right_border_cells"] = len(cells["right_border_cells"])
    max_angle = math.radians(config.max_line_angle_deg)
    fitted = [line for line in (left, right) if line is not None]
    if any(abs(line.angle) > max_angle for line in fitted) or (
            not fitted and abs(direction) > max_angle):
        return frame.result(RowStatus.NEAR_PERPENDICULAR, left_border=left, right_border=right,
                            grid=grid, row_direction=direction, **cells)
    if not fitted:
        return frame.result(RowStatus.NO_ROW, grid=grid, row_direction=direction, **cells)
    synthesised = None
    if left is None:
        left, synthesised = right.shifted(width), "left"
    elif right is None:
        right, synthesised = left.shifted(-width), "right"
    lane = apply_safety_margin(lane_for_mode(left, right, config.lane_mode),
                               config.safety_margin, config.min_lane_width)
    borders = _corridor_borders(sides.curves, width) or (left, right)
    obstacles = _inside_corridor(frame.centres, *borders, config)
    frame.counts["obstacle_points"] = len(obstacles)
    x_middle = 0.5 * (config.x_min + config.x_max)
    return frame.result(
        RowStatus.OK if synthesised is None else RowStatus.ONE_SIDE_MISSING,
        left_border=left, right_border=right, lane=lane, obstacle_points=obstacles, grid=grid,
        synthesised_side=synthesised, row_direction=middle_line(left, right).angle,
        row_width=_perpendicular_width(left, right, x_middle), row_bend=_bend_of(sides.curves),
        **cells)


def _bend_of(curves: ParallelBorders | None) -> float | None:
    curve = None if curves is None else (curves.left or curves.right)
    return None if curve is None else curve.bend


def _perpendicular_width(left: Line, right: Line, x: float) -> float:
    return float((left.y_at(x) - right.y_at(x)) * math.cos(middle_line(left, right).angle))


def _corridor_borders(curves: ParallelBorders | None, width: float
                      ) -> tuple[Parabola, Parabola] | None:
    """The curved borders for the obstacle test, a missing one synthesised like its line."""
    if curves is None:
        return None
    left, right = _seeds(curves.left, curves.right, width)
    return None if left is None or right is None else (left, right)


def _inside_corridor(centres: np.ndarray, left: Line | Parabola, right: Line | Parabola,
                     config: RowFitterConfig) -> np.ndarray:
    """Voxels strictly between the borders by more than the clearance: boxes, posts, people.

    Within the foliage band of a border only what reaches below foliage_height counts: a
    shoot hangs from the canopy with the ground visible under it, while anything standing
    beside the border has voxels down near z_min. On a bend the test follows the curved
    borders: their tangents cut through the inner row ahead and would report its leaves.
    """
    x, y, z = centres[0], centres[1], centres[2]
    depth = corridor_depth(left, right, x, y)
    inside = (depth > config.obstacle_clearance) & (
        (depth > config.foliage_band) | (z < config.foliage_height))
    return centres[:, inside].T.copy()
