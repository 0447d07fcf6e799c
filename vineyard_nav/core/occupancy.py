"""2D stages of the row fitter: occupancy grid, row direction, inner borders, robust lines.

The grid is indexed [i, j] with i the x slice (forward) and j the lateral cell (toward +y);
cell [i, j] covers x in origin_x + [i, i + 1) * resolution and likewise for y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.geometry import Line

# The row direction needs a few hundred cells, not every one of a dense frame.
MAX_DIRECTION_CELLS = 800


@dataclass(frozen=True, slots=True)
class OccupancyGrid:
    """The paper's Figure 3 map: obstacles flattened on the ground and the free space.

    occupied holds the projected voxels; free is the part of each x slice reachable from the
    lane centre without crossing an occupied cell, so everything outward of the first
    occupied cell (behind the inner edge of the plants) counts as occupied.
    """

    occupied: np.ndarray
    free: np.ndarray
    origin: tuple[float, float]
    resolution: float

    @property
    def x_centres(self) -> np.ndarray:
        return self.origin[0] + (np.arange(self.occupied.shape[0]) + 0.5) * self.resolution

    @property
    def y_centres(self) -> np.ndarray:
        return self.origin[1] + (np.arange(self.occupied.shape[1]) + 0.5) * self.resolution

    def occupied_cells(self) -> np.ndarray:
        """(K, 2) xy centres of the occupied cells."""
        i, j = np.nonzero(self.occupied)
        return np.column_stack([self.x_centres[i], self.y_centres[j]])


def project_to_grid(centres: np.ndarray, origin: tuple[float, float], resolution: float,
                    shape: tuple[int, int]) -> np.ndarray:
    """Boolean (nx, ny) occupancy of (3, M) voxel centres, heights discarded."""
    occupied = np.zeros(shape, dtype=bool)
    if centres.shape[1] == 0:
        return occupied
    i = np.floor((centres[0] - origin[0]) / resolution).astype(np.int64)
    j = np.floor((centres[1] - origin[1]) / resolution).astype(np.int64)
    inside = (i >= 0) & (i < shape[0]) & (j >= 0) & (j < shape[1])
    occupied[i[inside], j[inside]] = True
    return occupied


def tall_columns(centres: np.ndarray, origin: tuple[float, float], resolution: float,
                 shape: tuple[int, int], min_height: float) -> np.ndarray:
    """Boolean (nx, ny): the cells whose voxels reach min_height above the ground.

    A vine row stands tall in every column it fills (trunk, cordon, canopy, posts), while a
    cover crop or grass between the rows fills the lane with columns that stay low; only
    the tall columns can be a border.
    """
    tall = np.zeros(shape, dtype=bool)
    high = centres[:, centres[2] >= min_height] if centres.shape[1] else centres
    if high.shape[1] == 0:
        return tall
    i = np.floor((high[0] - origin[0]) / resolution).astype(np.int64)
    j = np.floor((high[1] - origin[1]) / resolution).astype(np.int64)
    inside = (i >= 0) & (i < shape[0]) & (j >= 0) & (j < shape[1])
    tall[i[inside], j[inside]] = True
    return tall


# Row direction -------------------------------------------------------------------------------
def row_direction(cells: np.ndarray, max_angle: float, step: float, bin_width: float) -> float:
    """Angle within +-max_angle whose normal projection of the cells is sharpest (1D Hough).

    Rows (dense canopy, trunks or posts alike) collapse into narrow peaks when projected
    across their true direction, so the sum of squared histogram counts peaks there; compact
    obstacles score the same at every angle and do not bias it. Unlike a principal axis this
    also holds in a 4 m pergola seen over 6 m, where the lateral spread exceeds the depth.
    A coarse search is refined to a quarter step; least squares sets the final slope.
    """
    cells = _thinned(cells)
    limit = math.degrees(max_angle)
    coarse = np.arange(-limit, limit + 1e-9, step)
    best = coarse[int(np.argmax(_sharpness(cells, np.radians(coarse), bin_width)))]
    fine = np.clip(np.arange(best - step, best + step + 1e-9, step / 4.0), -limit, limit)
    return float(np.radians(fine[int(np.argmax(_sharpness(cells, np.radians(fine),
                                                            bin_width)))]))


def dominant_direction(cells: np.ndarray, step: float, bin_width: float) -> float:
    """The sharpest direction over all angles [-90, 90): about 90 for a wall across the view.

    Only needed when no border fits, to tell a row seen across (NEAR_PERPENDICULAR) from no
    row at all, so it is not computed on ordinary frames.
    """
    cells = _thinned(cells)
    angles = np.arange(-90.0, 90.0, step)
    return float(np.radians(angles[int(np.argmax(_sharpness(cells, np.radians(angles),
                                                              bin_width)))]))


def _thinned(cells: np.ndarray) -> np.ndarray:
    """A stride sample: the direction needs a few hundred cells, not all of a dense frame."""
    if len(cells) > MAX_DIRECTION_CELLS:
        return cells[:: len(cells) // MAX_DIRECTION_CELLS + 1]
    return cells


def _sharpness(cells: np.ndarray, angles: np.ndarray, bin_width: float) -> np.ndarray:
    normals = np.stack([-np.sin(angles), np.cos(angles)])
    offsets = np.floor(cells @ normals / bin_width).astype(np.int64)
    offsets -= offsets.min()
    bins = int(offsets.max()) + 1
    flat = offsets + np.arange(len(angles)) * bins
    histogram = np.bincount(flat.ravel(), minlength=len(angles) * bins).reshape(len(angles), -1)
    return (histogram.astype(np.float64) ** 2).sum(axis=1)


# Inner borders -------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class BorderCandidates:
    """Per x slice, the free interval around the lane centre and the cells that bound it.

    right_index / left_index are the lateral cells of the first occupied cell on each side
    (-1 / ny when that side is open to the edge of the grid); open_slice is False where the
    centre cell itself is occupied or the centre leaves the grid.
    """

    x: np.ndarray
    right_index: np.ndarray
    left_index: np.ndarray
    open_slice: np.ndarray
    origin: tuple[float, float]
    resolution: float
    lateral_cells: int

    @property
    def left(self) -> np.ndarray:
        """(K, 2) xy of the left border candidates."""
        return self._cells(self.left_index < self.lateral_cells, self.left_index)

    @property
    def right(self) -> np.ndarray:
        return self._cells(self.right_index >= 0, self.right_index)

    def _cells(self, found: np.ndarray, index: np.ndarray) -> np.ndarray:
        mask = found & self.open_slice
        y = self.origin[1] + (index[mask] + 0.5) * self.resolution
        return np.column_stack([self.x[mask], y])

    def free(self) -> np.ndarray:
        """The (nx, ny) free space: cells reachable from the centre within their slice."""
        lateral = np.arange(self.lateral_cells)
        return ((lateral[None, :] > self.right_index[:, None])
                & (lateral[None, :] < self.left_index[:, None])
                & self.open_slice[:, None])

    def same_for(self, centre: Line) -> bool:
        """True when gathering from another centre is sure to find the same cells.

        That holds when every slice was open and the other centre stays inside each slice's
        free interval; a second gathering pass is skipped then (most frames).
        """
        if not np.all(self.open_slice):
            return False
        column = _centre_columns(centre, self.x, self.origin, self.resolution)
        return bool(np.all((column > self.right_index) & (column < self.left_index)))


def _centre_columns(centre: Line, x: np.ndarray, origin: tuple[float, float],
                    resolution: float) -> np.ndarray:
    return np.floor((centre.y_at(x) - origin[1]) / resolution).astype(np.int64)


def gather_inner_borders(occupied: np.ndarray, origin: tuple[float, float], resolution: float,
                         centre: Line) -> BorderCandidates:
    """Walk outward from the lane-centre estimate in every x slice at once.

    The first occupied cell toward +y is a left border candidate, toward -y a right one;
    what lies behind it is hidden by it. A slice whose centre cell is itself occupied (an
    obstacle on the centre line, or a wall across the view) tells nothing about the borders
    and is skipped; its cells are left to the obstacle report.
    """
    nx, ny = occupied.shape
    x = origin[0] + (np.arange(nx) + 0.5) * resolution
    column = _centre_columns(centre, x, origin, resolution)
    usable = (column >= 0) & (column < ny)
    column = np.clip(column, 0, ny - 1)
    lateral = np.arange(ny)
    at_or_left = lateral[None, :] >= column[:, None]
    left_hits = occupied & at_or_left
    right_hits = occupied & ~at_or_left
    left_index = np.where(left_hits.any(axis=1), np.argmax(left_hits, axis=1), ny)
    last = ny - 1 - np.argmax(right_hits[:, ::-1], axis=1)
    right_index = np.where(right_hits.any(axis=1), last, -1)
    open_slice = usable & ~occupied[np.arange(nx), column]
    return BorderCandidates(x, right_index, left_index, open_slice, origin, resolution, ny)


# Robust line fit -----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class BorderFit:
    """A least-squares border line and the cells it was fitted on."""

    line: Line
    cells: np.ndarray


def fit_border(candidates: np.ndarray, prior_slope: float, tolerance: float,
               min_cells: int, min_extent: float, iterations: int = 4) -> BorderFit | None:
    """Least squares y = a x + b on the densest consistent band of candidate cells.

    Candidates are first grouped by their offset across the prior direction: the inner edge
    is the largest band, while cells of the next row seen through a gap (further out) and of
    an obstacle in the row (further in) form smaller bands of their own and are left out.
    The band is then refined against the fitted line itself, so the prior direction only
    needs to be right within a few degrees.
    """
    if len(candidates) < min_cells:
        return None
    x, y = candidates[:, 0], candidates[:, 1]
    offsets = y - prior_slope * x
    order = np.sort(offsets)
    ends = np.searchsorted(order, order + 2.0 * tolerance, side="right")
    start = int(np.argmax(ends - np.arange(len(order))))
    centre = float(order[(start + ends[start] - 1) // 2])  # the band's middle candidate
    inliers = np.abs(offsets - centre) <= tolerance
    for _ in range(iterations):
        if np.count_nonzero(inliers) < min_cells or np.ptp(x[inliers]) < min_extent:
            return None
        line = _least_squares_line(x[inliers], y[inliers])
        refined = np.abs(y - line.y_at(x)) <= tolerance
        if np.array_equal(refined, inliers):
            return BorderFit(line, candidates[inliers])
        inliers = refined
    if np.count_nonzero(inliers) < min_cells or np.ptp(x[inliers]) < min_extent:
        return None
    return BorderFit(_least_squares_line(x[inliers], y[inliers]), candidates[inliers])


def _least_squares_line(x: np.ndarray, y: np.ndarray) -> Line:
    """Ordinary least squares y = a x + b, the paper's fit of each border."""
    count = len(x)
    x_mean, y_mean = float(np.add.reduce(x)) / count, float(np.add.reduce(y)) / count
    dx = x - x_mean
    slope = float(dx @ (y - y_mean) / (dx @ dx))
    return Line(slope, y_mean - slope * x_mean)
