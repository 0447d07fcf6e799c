"""Which cells make a border: tall columns only, and bends only where a border runs over them."""

from __future__ import annotations

import numpy as np
import pytest

from synthetic_rows import Vineyard, true_borders, vineyard_cloud
from vineyard_nav.core.geometry import Line, RowStatus
from vineyard_nav.core.inner_borders import _gather_and_fit
from vineyard_nav.core.occupancy import tall_columns
from vineyard_nav.core.row_fitting import RowFitter, RowFitterConfig
from vineyard_nav.core.transforms import CameraMount

OFFSET_TOLERANCE = 0.05


def _offset_error(line: Line | None, truth: Line) -> float:
    assert line is not None
    return abs(line.intercept - truth.intercept)


def _grid(config: RowFitterConfig, pieces) -> tuple[np.ndarray, tuple[float, float]]:
    """Occupancy of border lines given as (x_start, x_end, y_at_start, slope)."""
    origin = (config.x_min, -config.lateral_half_range)
    occupied = np.zeros(config.grid_shape, dtype=bool)
    resolution = config.grid_resolution
    for start, end, offset, slope in pieces:
        for x in np.arange(start, end, resolution):
            y = offset + slope * (x - start)
            occupied[int((x - origin[0]) / resolution), int((y - origin[1]) / resolution)] = True
    return occupied, origin


def test_two_short_stretches_that_do_not_overlap_fit_no_bend():
    """Left plants seen only far, right ones only near, each a little off straight: a shared
    parabola through both turned them into a tight bend whose tangent tilted both borders
    9 degrees. Neither border runs over such a bend, so the straight fits stay."""
    config = RowFitterConfig()
    occupied, origin = _grid(config, [(3.0, 6.0, 0.9, 0.1), (config.x_min, 2.8, -0.9, -0.1)])
    sides = _gather_and_fit(occupied, origin, config, 0.0, 1.8)
    assert sides.curves is None
    assert sides.left.line.slope == pytest.approx(0.1, abs=0.02)
    assert sides.right.line.slope == pytest.approx(-0.1, abs=0.02)


def test_a_bend_seen_along_both_borders_is_still_fitted():
    config = RowFitterConfig()
    bend = 1.0 / 24.0
    occupied, origin = _grid(config, [])
    resolution = config.grid_resolution
    for x in np.arange(config.x_min, config.x_max, resolution):
        for offset in (0.9, -0.9):
            y = offset + bend * x * x
            occupied[int((x - origin[0]) / resolution), int((y - origin[1]) / resolution)] = True
    sides = _gather_and_fit(occupied, origin, config, 0.0, 1.8)
    assert sides.curves is not None
    assert sides.curves.left.bend == pytest.approx(bend, rel=0.3)


def test_a_cover_crop_between_the_rows_is_not_a_border():
    """Grass up to 0.25 m across the lane stands above z_min; its innermost blades were the
    borders, 0.7 m inside the rows. Only columns reaching border_min_height are borders."""
    scene = Vineyard(grass_height=0.25)
    points = vineyard_cloud(scene, seed=1, mount=CameraMount())
    result = RowFitter().fit(points)
    left, right = true_borders(scene)
    assert result.status is RowStatus.OK
    assert _offset_error(result.left_border, left) <= OFFSET_TOLERANCE
    assert _offset_error(result.right_border, right) <= OFFSET_TOLERANCE
    blades = RowFitter(RowFitterConfig(border_min_height=0.0)).fit(points)
    assert _offset_error(blades.left_border, left) > 0.3  # the crop it replaces


def test_only_columns_reaching_the_height_are_tall():
    centres = np.array([[1.05, 1.05, 2.05], [0.05, 0.05, 0.05], [0.2, 0.9, 0.3]])
    tall = tall_columns(centres, (0.0, 0.0), 0.1, (30, 10), 0.45)
    assert tall[10, 0] and not tall[20, 0]
    assert np.count_nonzero(tall) == 1


def test_a_border_height_above_the_crop_is_refused_by_name():
    with pytest.raises(ValueError, match="border_min_height"):
        RowFitterConfig(border_min_height=1.6, z_max=1.5).validate()
