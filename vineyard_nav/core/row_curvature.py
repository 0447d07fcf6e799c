"""Curved inner borders: two parallel parabolas y = b_i + a x + c x^2 over the region of interest.

A straight line fitted over L = 6 m of a row of radius R is off by c L^2 / 6 (c = 1 / 2R) at
the rover, about 0.25 m at R = 12 m, and it cuts through the inner border far ahead, which
then reports the border's own foliage as obstacle points. Rows are planted parallel, so the
slope a and the bend c are shared by both borders and only the offsets b_i differ: both
sides' cells estimate the shape together, which halves its variance. The bend is shrunk
toward 0 (ridge) so a fit on few cells or a short stretch of row stays straight.

The row messages keep their straight lines: the tangents of the parabolas at a look-ahead
distance. The row follower bends them again for the NMPC, by the curvature RowBendEstimator
measures from how those tangents turn per metre driven.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.geometry import Lane, Line


@dataclass(frozen=True, slots=True)
class Parabola:
    """y = offset + slope x + bend x^2 in the rover frame (bend = curvature / 2 at x = 0)."""

    offset: float
    slope: float
    bend: float

    @classmethod
    def of_line(cls, line: Line) -> Parabola:
        return cls(line.intercept, line.slope, 0.0)

    def y_at(self, x: float | np.ndarray) -> float | np.ndarray:
        return self.offset + self.slope * x + self.bend * x * x

    def slope_at(self, x: float | np.ndarray) -> float | np.ndarray:
        return self.slope + 2.0 * self.bend * x

    def tangent(self, x: float) -> Line:
        """The straight line touching the parabola at x: what the NMPC follows."""
        slope = float(self.slope_at(x))
        return Line(slope, float(self.y_at(x)) - slope * x)

    def shifted(self, lateral: float) -> Parabola:
        """Moved sideways by a perpendicular distance at the rover (positive toward +y)."""
        return Parabola(self.offset + lateral * math.hypot(1.0, self.slope), self.slope,
                        self.bend)

    def signed_distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Approximate perpendicular distance of points, positive on the +y (left) side."""
        return (y - self.y_at(x)) / np.hypot(1.0, self.slope_at(x))


@dataclass(frozen=True, slots=True)
class CurveFitSettings:
    """How the parallel parabolas are fitted; see RowFitterConfig for each value's reason."""

    tolerance: float
    min_cells: int
    min_extent: float
    bend_penalty: float  # ridge weight on the bend, in squared metres of residual per unit
    max_bend: float
    iterations: int = 8  # the band grows along a bend by a stretch per iteration


@dataclass(frozen=True, slots=True)
class ParallelBorders:
    """The fitted parabolas (None for a side without enough cells) and their inlier cells."""

    left: Parabola | None
    right: Parabola | None
    left_cells: np.ndarray
    right_cells: np.ndarray

    @property
    def fitted(self) -> int:
        return (self.left is not None) + (self.right is not None)


def bend_penalty(cell_noise: float, curvature_prior: float) -> float:
    """Ridge weight of a Gaussian prior on the curvature: noise^2 / (prior / 2)^2."""
    return (cell_noise / (0.5 * curvature_prior)) ** 2


def fit_parallel_borders(left_cells: np.ndarray, right_cells: np.ndarray,
                         seeds: tuple[Parabola | None, Parabola | None],
                         settings: CurveFitSettings) -> ParallelBorders | None:
    """Least squares of both borders with a shared slope and bend, on bands around the seeds.

    Each side's inliers are its candidate cells within the tolerance of the current curve;
    the band grows along the row as the fit bends toward it, and cells of an obstacle or of
    the next row seen through a gap stay outside. A side seeded None stays out of the fit.
    """
    candidates = (np.asarray(left_cells, dtype=float).reshape(-1, 2),
                  np.asarray(right_cells, dtype=float).reshape(-1, 2))
    curves = list(seeds)
    inliers = [_band(cells, curve, settings.tolerance)
               for cells, curve in zip(candidates, curves, strict=True)]
    for _ in range(settings.iterations):
        usable = [_usable(cells[mask], settings) if curve is not None else False
                  for cells, mask, curve in zip(candidates, inliers, curves, strict=True)]
        if not any(usable):
            return None
        fitted = _joint_least_squares([cells[mask] if use else None for cells, mask, use
                                       in zip(candidates, inliers, usable, strict=True)],
                                      settings)
        refined = [_band(cells, curve, settings.tolerance)
                   for cells, curve in zip(candidates, fitted, strict=True)]
        settled = all(np.array_equal(a, b) for a, b in zip(refined, inliers, strict=True))
        curves, inliers = fitted, refined
        if settled:
            break
    curves = [curve if curve is not None and _usable(cells[mask], settings) else None
              for cells, mask, curve in zip(candidates, inliers, curves, strict=True)]
    if not any(curve is not None for curve in curves):
        return None
    return ParallelBorders(curves[0], curves[1], candidates[0][inliers[0]],
                           candidates[1][inliers[1]])


def _band(cells: np.ndarray, curve: Parabola | None, tolerance: float) -> np.ndarray:
    if curve is None or not len(cells):
        return np.zeros(len(cells), dtype=bool)
    return np.abs(cells[:, 1] - curve.y_at(cells[:, 0])) <= tolerance


def _usable(cells: np.ndarray, settings: CurveFitSettings) -> bool:
    return len(cells) >= settings.min_cells and float(np.ptp(cells[:, 0])) >= settings.min_extent


def _joint_least_squares(sides: list[np.ndarray | None], settings: CurveFitSettings
                         ) -> list[Parabola | None]:
    """Unknowns (slope, bend, one offset per present side); ridge row on the bend."""
    present = [index for index, cells in enumerate(sides) if cells is not None]
    rows, targets = [], []
    for column, index in enumerate(present):
        cells = sides[index]
        x = cells[:, 0]
        offsets = np.zeros((len(x), len(present)))
        offsets[:, column] = 1.0
        rows.append(np.column_stack([x, x * x, offsets]))
        targets.append(cells[:, 1])
    design, target = np.vstack(rows), np.concatenate(targets)
    ridge = np.zeros((1, design.shape[1]))
    ridge[0, 1] = math.sqrt(settings.bend_penalty)
    solution = np.linalg.lstsq(np.vstack([design, ridge]), np.append(target, 0.0),
                               rcond=None)[0]
    if abs(solution[1]) > settings.max_bend:  # tighter than any row: hold the bend at the limit
        bend = math.copysign(settings.max_bend, solution[1])
        reduced = np.delete(design, 1, axis=1)
        rest = np.linalg.lstsq(reduced, target - bend * design[:, 1], rcond=None)[0]
        solution = np.insert(rest, 1, bend)
    slope, bend = float(solution[0]), float(solution[1])
    curves: list[Parabola | None] = [None, None]
    for column, index in enumerate(present):
        curves[index] = Parabola(float(solution[2 + column]), slope, bend)
    return curves


def sagitta(curves: ParallelBorders) -> float:
    """How far the fitted bend moves the border from its chord over the stretch seen [m]."""
    cells = [c for c in (curves.left_cells, curves.right_cells) if len(c)]
    curve = curves.left if curves.left is not None else curves.right
    if not cells or curve is None:
        return 0.0
    x = np.concatenate([c[:, 0] for c in cells])
    return abs(curve.bend) * float(np.ptp(x)) ** 2 / 4.0


def corridor_depth(left: Parabola, right: Parabola, x: np.ndarray, y: np.ndarray
                   ) -> np.ndarray:
    """How far points are inside both curved borders (negative outside either)."""
    return np.minimum(-left.signed_distance(x, y), right.signed_distance(x, y))


def perpendicular_width(left: Parabola, right: Parabola) -> float:
    """Border-to-border width across the row (the offsets differ at every x alike)."""
    return float((left.offset - right.offset) / math.hypot(1.0, left.slope))


def tangents_at_origin(lane: Lane, bend: float, depth: float) -> Lane:
    """Lines touching the bent curves at x = 0, from lines touching them at x = depth.

    The row fitter hands on the tangents of its parabolas at its tangent distance; the
    NMPC's lane is line + c x^2, which touches its line at the rover. The same parabola
    y = b + a x + c x^2 is, around x_t, (y_t + a_t (x - x_t)) + c (x - x_t)^2.
    """
    def moved(line: Line) -> Line:
        return Line(line.slope - 2.0 * bend * depth, line.intercept + bend * depth * depth)

    return Lane(moved(lane.left), moved(lane.right))


class RowBendEstimator:
    """The row's bend c from how the tracked lane turns per metre driven, without a map.

    Only straight lines reach the NMPC (the row topics and the fitter's result carry the
    tangents of its curve), but each is the row's heading where it touches the row. Added
    to the rover's own heading from odometry, successive tangents give the row's heading
    against the distance driven; its slope over the last `window` metres is the curvature
    the plan bends its lane by. The estimate lags the row by about half the window, and a
    bend tighter than any vineyard row (max_curvature) is clipped.
    """

    def __init__(self, window: float, max_curvature: float, gap: float = 1.0) -> None:
        self.window = window
        self.max_curvature = max_curvature
        self.gap = gap  # seconds without a sample that break the row's history
        self.reset()

    def reset(self) -> None:
        self._travelled = 0.0
        self._heading = 0.0
        self._samples: list[tuple[float, float]] = []  # (metres driven, row heading)
        self._last_time: float | None = None

    def add(self, time: float, moved: tuple[float, float, float], slope: float | None
            ) -> None:
        """The rover moved by `moved` (x, y, theta in the previous call's frame) and now sees
        the row's middle line with this slope (None: no lane this frame)."""
        if self.window <= 0.0:
            return
        self._travelled += math.hypot(moved[0], moved[1])
        self._heading += moved[2]
        if slope is None:
            return
        if self._last_time is not None and time - self._last_time > self.gap:
            self._samples.clear()
        self._last_time = time
        heading = self._heading + math.atan(slope)
        if self._samples:
            # Keep the heading continuous: a tangent never turns a half-turn between frames.
            previous = self._samples[-1][1]
            heading = previous + math.remainder(heading - previous, 2.0 * math.pi)
        self._samples.append((self._travelled, heading))
        start = self._travelled - self.window
        while self._samples and self._samples[0][0] < start:
            self._samples.pop(0)

    def curvature(self) -> float:
        """Row heading change per metre over the window, 0 until half a window is driven."""
        if len(self._samples) < 3:
            return 0.0
        driven, heading = np.array(self._samples).T
        if float(driven[-1] - driven[0]) < 0.5 * self.window:
            return 0.0
        centred = driven - driven.mean()
        curvature = float(centred @ (heading - heading.mean()) / (centred @ centred))
        return max(-self.max_curvature, min(self.max_curvature, curvature))

    def bend(self, slope: float) -> float:
        """c of y = b + a x + c x^2 for the current slope a (1/R = 2c / (1 + a^2)^1.5)."""
        return 0.5 * self.curvature() * (1.0 + slope * slope) ** 1.5
