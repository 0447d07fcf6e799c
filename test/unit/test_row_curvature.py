"""Curved inner borders: parallel parabolas, their tangents, and the fitter on a bent row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vineyard_nav.core.geometry import Lane, Line, RowStatus
from vineyard_nav.core.row_curvature import (
    CurveFitSettings,
    Parabola,
    RowBendEstimator,
    bend_penalty,
    fit_parallel_borders,
    sagitta,
    tangents_at_origin,
)
from vineyard_nav.core.row_fitting import RowFitter, RowFitterConfig

SETTINGS = CurveFitSettings(tolerance=0.1, min_cells=6, min_extent=0.5,
                            bend_penalty=bend_penalty(0.05, 0.05), max_bend=0.0625)


def border_cells(offset: float, slope: float, bend: float, noise: float = 0.02,
                 start: float = 1.0, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.arange(start, 6.0, 0.05) + 0.025
    return np.column_stack([x, offset + slope * x + bend * x * x
                            + rng.normal(0.0, noise, len(x))])


def test_a_12_m_bend_is_recovered_by_both_sides_together():
    bend = 1.0 / 24.0  # radius 12 m
    left, right = border_cells(0.9, 0.05, bend, seed=1), border_cells(-0.9, 0.05, bend, seed=2)
    curves = fit_parallel_borders(left, right, (Parabola(0.9, 0.1, 0.0), Parabola(-0.9, 0.1, 0.0)),
                                  SETTINGS)
    assert curves is not None and curves.fitted == 2
    assert curves.left.bend == pytest.approx(bend, abs=0.003)
    assert curves.left.offset == pytest.approx(0.9, abs=0.03)
    assert curves.right.offset == pytest.approx(-0.9, abs=0.03)
    assert sagitta(curves) > 0.2


def test_cells_of_the_next_row_and_an_obstacle_stay_out_of_the_band():
    bend = 1.0 / 24.0
    left = border_cells(0.9, 0.0, bend, seed=3)
    right = border_cells(-0.9, 0.0, bend, seed=4)
    gap = (right[:, 0] > 3.0) & (right[:, 0] < 4.0)
    right[gap, 1] -= 1.8  # the next row seen through a gap
    box = np.column_stack([np.full(8, 2.0), np.linspace(-0.5, -0.3, 8)])  # a box in the lane
    curves = fit_parallel_borders(left, np.vstack([right, box]),
                                  (Parabola(0.9, 0.0, 0.0), Parabola(-0.9, 0.0, 0.0)), SETTINGS)
    assert curves is not None
    assert curves.right.bend == pytest.approx(bend, abs=0.003)
    assert not np.any(curves.right_cells[:, 0] == 2.0)
    assert np.all(np.abs(curves.right_cells[:, 1] - curves.right.y_at(curves.right_cells[:, 0]))
                  <= 0.1)


def test_one_side_alone_still_fits_its_bend():
    left = border_cells(0.9, 0.0, -1.0 / 30.0)
    curves = fit_parallel_borders(left, np.zeros((0, 2)), (Parabola(0.9, 0.0, 0.0), None),
                                  SETTINGS)
    assert curves is not None and curves.right is None
    assert curves.left.bend == pytest.approx(-1.0 / 30.0, abs=0.003)


def test_a_short_stretch_is_held_nearly_straight_by_the_prior():
    short = border_cells(0.9, 0.0, 0.0, noise=0.04, start=5.0, seed=5)[:12]  # 0.6 m of row
    curves = fit_parallel_borders(short, np.zeros((0, 2)), (Parabola(0.9, 0.0, 0.0), None),
                                  CurveFitSettings(0.1, 6, 0.5, bend_penalty(0.05, 0.05), 0.0625))
    assert curves is not None
    assert sagitta(curves) < 0.01


def test_a_bend_beyond_the_limit_is_held_at_it():
    left = border_cells(0.9, 0.0, 0.2, noise=0.0)
    curves = fit_parallel_borders(left, np.zeros((0, 2)), (Parabola(0.9, 0.0, 0.2), None),
                                  SETTINGS)
    assert curves is not None
    assert curves.left.bend == pytest.approx(SETTINGS.max_bend)


def test_tangent_touches_the_parabola():
    curve = Parabola(0.5, 0.1, 0.04)
    line = curve.tangent(0.4)
    assert line.y_at(0.4) == pytest.approx(curve.y_at(0.4))
    assert line.slope == pytest.approx(0.1 + 2 * 0.04 * 0.4)
    assert curve.shifted(0.2).offset == pytest.approx(0.5 + 0.2 * math.hypot(1.0, 0.1))


def curved_row_cloud(bend: float, half_width: float = 0.9, seed: int = 0) -> np.ndarray:
    """Two walls of canopy along y = +-half_width + bend x^2, in base_link."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.3, 6.5, 40_000)
    side = np.where(rng.random(len(x)) < 0.5, 1.0, -1.0)
    depth = rng.uniform(0.0, 0.4, len(x))
    y = side * (half_width + depth) + bend * x * x
    z = rng.uniform(0.3, 1.6, len(x))
    return np.column_stack([x, y, z])


def test_the_fitter_hands_on_tangents_of_a_12_m_bend_and_no_leaves_as_obstacles():
    bend = 1.0 / 24.0
    result = RowFitter(RowFitterConfig(ground_levelling=False)).fit(curved_row_cloud(bend))
    assert result.status is RowStatus.OK
    x = RowFitterConfig().tangent_distance
    slope = 2.0 * bend * x
    for line, offset in ((result.left_border, 0.9), (result.right_border, -0.9)):
        assert line.slope == pytest.approx(slope, abs=0.02)
        assert line.y_at(x) == pytest.approx(offset + bend * x * x, abs=0.05)
    assert len(result.obstacle_points) == 0  # the inner row ahead is border, not obstacle
    assert result.row_bend == pytest.approx(bend, abs=0.01)
    straight = RowFitter(RowFitterConfig(ground_levelling=False, curved_borders=False)).fit(
        curved_row_cloud(bend))
    assert len(straight.obstacle_points) > 0 or abs(
        straight.left_border.y_at(x) - (0.9 + bend * x * x)) > 0.1


def test_a_straight_row_keeps_the_straight_fits():
    cloud = curved_row_cloud(0.0, seed=2)
    curved = RowFitter(RowFitterConfig(ground_levelling=False)).fit(cloud)
    straight = RowFitter(RowFitterConfig(ground_levelling=False, curved_borders=False)).fit(cloud)
    assert curved.left_border == straight.left_border
    assert curved.right_border == straight.right_border
    assert curved.row_bend is None


def drive_along_arc(estimator: RowBendEstimator, radius: float, metres: float,
                    step: float = 0.04, lag: float = 0.0) -> None:
    """The rover on the centre of a row of this radius, heading `lag` rad behind it, seeing
    the tangent 0.4 m ahead: the frames a row follower would give the estimator."""
    turn = step / radius
    moved = (radius * math.sin(turn), radius * (1.0 - math.cos(turn)), turn)
    for index in range(round(metres / step)):
        estimator.add(0.1 * index, moved, math.tan(0.4 / radius + lag))


@pytest.mark.parametrize("radius", [12.0, -20.0])
def test_bend_estimator_measures_the_row_curvature_from_turning_tangents(radius):
    estimator = RowBendEstimator(window=1.5, max_curvature=0.125)
    drive_along_arc(estimator, radius, 0.6)
    assert estimator.curvature() == 0.0  # less than half a window driven: straight
    drive_along_arc(estimator, radius, 3.0)
    assert estimator.curvature() == pytest.approx(1.0 / radius, rel=0.02)
    assert estimator.bend(0.0) == pytest.approx(0.5 / radius, rel=0.02)


def test_bend_estimator_is_zero_on_a_straight_row_and_clips_a_too_tight_bend():
    estimator = RowBendEstimator(window=1.5, max_curvature=0.125)
    for index in range(100):
        estimator.add(0.1 * index, (0.04, 0.0, 0.0), 0.02)
    assert estimator.curvature() == pytest.approx(0.0, abs=1e-9)
    estimator.reset()
    drive_along_arc(estimator, 3.0, 3.0)
    assert estimator.curvature() == pytest.approx(0.125)


def test_tangents_at_origin_touch_the_same_parabola():
    curve = Parabola(0.7, 0.1, 0.04)
    depth = 0.4
    lane = Lane(curve.tangent(depth), curve.shifted(-1.0).tangent(depth))
    moved = tangents_at_origin(lane, curve.bend, depth)
    assert moved.left.slope == pytest.approx(curve.slope)
    assert moved.left.intercept == pytest.approx(curve.offset)
    x = np.linspace(0.0, 3.0, 7)
    assert np.allclose(moved.left.y_at(x) + curve.bend * x * x, curve.y_at(x))
    assert tangents_at_origin(lane, 0.0, depth) == lane
    assert isinstance(moved.right, Line)
