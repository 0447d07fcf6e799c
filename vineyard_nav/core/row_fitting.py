"""The paper's point-cloud pipeline: one RGB-D cloud in, two inner row borders and obstacles out.

Pure numpy (no rclpy, no Open3D on the fast path) so the ROS node, the simulator, the bench
and the tests run the same code. Order of the fast path, and why it differs from the paper:

1. ground levelling (optional): a ground plane from a stride sample of the low points is
   folded into the camera transform, so a rolled or pitched rover still crops grass away;
2. transform and crop: the region of interest and height band are applied first, because
   voxelising and filtering the whole frame (Open3D: 60-300 ms) costs far more than
   cropping it first (1-2 ms; `vineyard-nav bench perception` measures both), and what
   the crop removes never reaches a border;
3. voxels at r_v on a dense lattice, then the paper's statistical k-NN test on the lattice's
   neighbour counts (only the few thousand voxels that survive the crop);
4. empty-view test (f_points), projection to a 2D grid, inner borders per x slice, robust
   least squares lines, safety margin R and lane choice.

baseline_fit follows the paper's literal order with Open3D (voxel and statistical filter of the
whole cloud, then crop) and shares steps 4 onward; the bench compares the two.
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
)
from vineyard_nav.core.occupancy import fit_border as _fit_border
from vineyard_nav.core.row_curvature import (
    Parabola,
    ParallelBorders,
    corridor_depth,
    fit_parallel_borders,
    sagitta,
)
from vineyard_nav.core.row_fitter_config import RowFitterConfig
from vineyard_nav.core.sensor_model import SensorModel
from vineyard_nav.core.transforms import transform_points
from vineyard_nav.core.vegetation import traversable, vegetation_voxels
from vineyard_nav.core.visibility import ViewCheck, VisibilityConfig, check_view
from vineyard_nav.core.voxel_filter import (
    MAX_DENSE_VOXELS,
    CroppedKeys,
    GroundPlane,
    StageTimer,
    VoxelLattice,
    crop_to_voxel_keys,
    estimate_ground,
    ground_candidates,
    neighbour_counts,
    neighbour_radius,
    statistical_keep,
    voxelise,
)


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


class RowFitter:
    """The fast pipeline. Keeps one piece of state: the width of the last two-sided fit.

    Run its process with OMP_NUM_THREADS=1: numpy's OpenBLAS otherwise spreads the transform
    over both cores and, on a loaded machine, takes 10x longer waiting for the busy one.
    """

    def __init__(self, config: RowFitterConfig | None = None,
                 sensor: SensorModel | None = None,
                 visibility: VisibilityConfig | None = None) -> None:
        """sensor: the depth sensor's geometry, for telling a blind view (BLIND) from an
        empty one; None checks only the count of valid points."""
        self.config = config or RowFitterConfig()
        self.config.validate()
        self.sensor = sensor
        self.visibility = visibility or VisibilityConfig()
        self.visibility.validate()
        self._box = self.config.crop_box
        self._lattice = VoxelLattice.over(self._box, self.config.voxel_size,
                                          neighbour_radius(self.config.noise_neighbours))
        self.last_row_width: float | None = None
        self._slots: np.ndarray | None = None  # scratch for the vegetation test, on demand
        self._ground: GroundPlane | None = None  # last frame's, tried before RANSAC

    def reset(self) -> None:
        """Forget the remembered row width and ground (new row, new vineyard block)."""
        self.last_row_width = None
        self._ground = None

    def fit(self, points_base: np.ndarray, colours: np.ndarray | None = None,
            pixels: int | None = None) -> RowFitResult:
        """Fit an (N, 3) cloud already in base_link (NaN rows are invalid points).

        colours: optional (N,) PCL-packed rgb of the same rows, used only to recognise
        traversable vegetation among the obstacle points (traversable_vegetation).
        pixels: the pixel count of an organised frame (None for an unorganised cloud).
        """
        return self._run(points_base, np.eye(4), False, colours, pixels)

    def fit_camera(self, points_camera: np.ndarray, camera_to_base: np.ndarray,
                   colours: np.ndarray | None = None, pixels: int | None = None
                   ) -> RowFitResult:
        """Fit an (N, 3) optical-frame cloud; the transform is part of the timed pipeline.

        Pixels with NaN or non-positive depth (optical z) are invalid and do not count toward
        f_points, as realsense2_camera marks missing depth that way.
        """
        return self._run(points_camera, camera_to_base, True, colours, pixels)

    def _run(self, points: np.ndarray, matrix: np.ndarray, optical_depth: bool,
             colours: np.ndarray | None = None, pixels: int | None = None) -> RowFitResult:
        timer = StageTimer()
        problem = _input_problem(points, matrix)
        if problem is not None:
            return RowFitResult(RowStatus.INVALID_INPUT,
                                stage_counts={"input": _length(points)},
                                stage_times=timer.total())
        points = np.asarray(points)
        level = _levelled(points, np.asarray(matrix, dtype=np.float64), self.config,
                          self._ground)
        self._ground = level.ground
        timer.lap("levelling")
        cropped = crop_to_voxel_keys(points, level.transform, self._lattice, optical_depth,
                                     timer)
        sample, stride = _view_sample(points, level.transform, optical_depth)
        view = check_view(sample, self.sensor, self.visibility, pixels=pixels, stride=stride,
                          valid_points=cropped.valid)
        fraction = _footprint_fraction(sample, self.config)
        if view.blind:
            timer.lap("view")
            return RowFitResult(RowStatus.BLIND, view_fraction=fraction, ground=level.ground,
                                levelling_matrix=level.levelling, view=view,
                                stage_counts={"input": len(points), "valid": cropped.valid},
                                stage_times=timer.total())
        voxels = voxelise(cropped.keys, self._lattice)
        timer.lap("voxel")
        keep = statistical_keep(neighbour_counts(voxels, self._lattice),
                                self.config.noise_std_ratio, higher_is_worse=False)
        kept = voxels.keys[keep]
        centres = self._lattice.centres(kept)
        timer.lap("filter")
        occupied = None
        if self.config.grid_resolution == self.config.voxel_size:  # same lattice: exact
            occupied = np.zeros(self.config.grid_shape, dtype=bool)
            occupied[self._lattice.columns(kept)] = True
        counts = {"input": len(points), "valid": cropped.valid,
                  "cropped": len(cropped.keys), "voxels": len(voxels.keys),
                  "filtered": centres.shape[1]}
        frame = _Survivors(centres, fraction, counts, level, occupied)
        width = self.last_row_width if self.config.remember_row_width else None
        result = _fit_rows(frame, self.config, timer, width)
        if result.status is RowStatus.OK:
            self.last_row_width = result.row_width
        if self.config.traversable_vegetation and colours is not None:
            result = self._without_vegetation(result, cropped, colours)
        return result

    def _without_vegetation(self, result: RowFitResult, cropped: CroppedKeys,
                            colours: np.ndarray) -> RowFitResult:
        """The result with the obstacle points of low green vegetation removed."""
        obstacles = result.obstacle_points
        colours = np.asarray(colours).reshape(-1)
        if not len(obstacles) or len(colours) != result.stage_counts.get("input", -1):
            return result
        keys = self._lattice.keys_of(obstacles)
        if self._slots is None and self._lattice.cells <= MAX_DENSE_VOXELS:
            self._slots = np.full(self._lattice.cells, -1, dtype=np.int32)
        voxel_green = vegetation_voxels(keys, cropped.keys, colours[cropped.indices],
                                        self._slots)
        config = self.config
        drop = traversable(self._lattice.columns(keys), obstacles[:, 2], voxel_green,
                           config.vegetation_excess_green, config.vegetation_max_height)
        counts = {**result.stage_counts, "vegetation_points": int(np.count_nonzero(drop)),
                  "obstacle_points": int(len(obstacles) - np.count_nonzero(drop))}
        return replace(result, obstacle_points=obstacles[~drop], stage_counts=counts)


# Points sampled for the view statistics: plenty for a share and a corridor count.
VIEW_SAMPLE = 4000


def _view_sample(points: np.ndarray, matrix: np.ndarray,
                 optical_depth: bool) -> tuple[np.ndarray, int]:
    """A stride sample of the valid points in the levelled rover frame, and the stride."""
    stride = max(1, len(points) // VIEW_SAMPLE)
    sample = np.asarray(points[::stride], dtype=np.float64)
    valid = np.all(np.isfinite(sample), axis=1)
    if optical_depth:
        valid &= sample[:, 2] > 0.0
    return transform_points(sample[valid], matrix), stride


def _footprint_fraction(sample: np.ndarray, config: RowFitterConfig) -> float:
    """f_points' statistic: of the points over the crop's footprint (ahead, within the
    lateral range, below z_max), the share inside the height band.

    The paper divides by every valid point, which suits a forward camera; a 360-degree
    lidar puts most of its points behind or beside the rover, outside any crop, and a
    frame showing both rows came out as an empty view. Over the footprint the statistic
    means the same for both: how much of what is seen ahead stands in the band.
    """
    if not len(sample):
        return 0.0
    x, y, z = sample[:, 0], sample[:, 1], sample[:, 2]
    footprint = ((x >= config.x_min) & (x < config.x_max)
                 & (np.abs(y) < config.lateral_half_range) & (z < config.z_max))
    total = int(np.count_nonzero(footprint))
    if not total:
        return 0.0
    return int(np.count_nonzero(footprint & (z >= config.z_min))) / total


def _length(points) -> int:
    try:
        return len(points)
    except TypeError:
        return 0


def _input_problem(points, matrix) -> str | None:
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3 or not np.issubdtype(points.dtype, np.number):
        return f"points must be an (N, 3) numeric array, got shape {points.shape}"
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
        return "camera_to_base must be a finite 4x4 matrix"
    return None


@dataclass(frozen=True, slots=True)
class _Levelling:
    """The ground plane found (or None), its levelling, and the transform it is folded into."""

    ground: GroundPlane | None
    levelling: np.ndarray
    transform: np.ndarray


def _levelled(points: np.ndarray, matrix: np.ndarray, config: RowFitterConfig,
              previous: GroundPlane | None = None) -> _Levelling:
    ground = None
    if config.ground_levelling and len(points):
        search = config.ground_search
        candidates = ground_candidates(points, matrix, config.crop_box, search)
        ground = estimate_ground(candidates, search, previous)
    if ground is None:
        return _Levelling(None, np.eye(4), matrix)
    levelling = ground.levelling_matrix()
    return _Levelling(ground, levelling, levelling @ matrix)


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
    if frame.view_fraction < config.min_point_fraction or frame.counts["valid"] == 0:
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
    sides = _gather_and_fit(occupied, origin, config, direction, width)
    timer.lap("borders")
    frame.counts["left_candidates"], frame.counts["right_candidates"] = sides.candidates
    grid = OccupancyGrid(occupied, sides.gathered.free(), origin, config.grid_resolution)
    if not sides.fitted:
        direction = dominant_direction(cells, config.direction_step_deg, bin_width)
    return _classify(frame, sides, direction, width, config, grid)


def _gather_and_fit(occupied: np.ndarray, origin: tuple[float, float],
                    config: RowFitterConfig, direction: float, width: float) -> _Sides:
    """Two passes: from a centre line through the rover along the row direction, then from
    the middle of what the first pass fitted (skipped when it would find the same cells);
    with curved borders, a third from the middle of the curves the straight fits seed."""
    sides = _fit_sides(occupied, origin, config, Line(math.tan(direction), 0.0))
    centre = _centre_from(sides, width)
    if centre is not None and not sides.gathered.same_for(centre):
        second = _fit_sides(occupied, origin, config, centre)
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
    if sagitta(curves) < config.min_row_sagitta:
        return sides  # no measurable bend: the straight fits, unbiased by a shared shape
    return _Sides(_tangent_fit(curves.left, curves.left_cells, config),
                  _tangent_fit(curves.right, curves.right_cells, config),
                  gathered, sides.candidates, curves)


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
        row_width=_perpendicular_width(left, right, x_middle), **cells)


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


# The paper's literal order, for comparison ---------------------------------------------------
def baseline_fit(points_base: np.ndarray, config: RowFitterConfig | None = None) -> RowFitResult:
    """The paper's order with Open3D: voxels and statistical filter of the whole cloud, crop.

    Stateless (a missing side always uses nominal_row_width). Slow: for the bench and tests.
    """
    return _baseline(points_base, np.eye(4), config or RowFitterConfig(), optical_depth=False)


def baseline_fit_camera(points_camera: np.ndarray, camera_to_base: np.ndarray,
                        config: RowFitterConfig | None = None) -> RowFitResult:
    """baseline_fit of an optical-frame cloud, transformed in float64 by transform_points."""
    return _baseline(points_camera, camera_to_base, config or RowFitterConfig(),
                     optical_depth=True)


def _baseline(points: np.ndarray, matrix: np.ndarray, config: RowFitterConfig,
              optical_depth: bool) -> RowFitResult:
    import open3d as o3d

    config.validate()
    timer = StageTimer()
    if _input_problem(points, matrix) is not None:
        return RowFitResult(RowStatus.INVALID_INPUT, stage_counts={"input": _length(points)},
                            stage_times=timer.total())
    points = np.asarray(points)
    level = _levelled(points, np.asarray(matrix, dtype=np.float64), config)
    timer.lap("levelling")
    valid = np.all(np.isfinite(points), axis=1)
    if optical_depth:
        valid &= points[:, 2] > 0.0
    base = transform_points(points[valid], level.transform)
    timer.lap("transform")
    box = config.crop_box
    raw_inside = int(np.count_nonzero(box.contains(base.T)))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(base)))
    cloud = cloud.voxel_down_sample(config.voxel_size)
    voxels = len(cloud.points)
    timer.lap("voxel")
    if voxels > config.noise_neighbours:
        cloud, _ = cloud.remove_statistical_outlier(config.noise_neighbours,
                                                    config.noise_std_ratio)
    filtered = np.asarray(cloud.points).T
    timer.lap("filter")
    centres = filtered[:, box.contains(filtered)] if filtered.size else np.zeros((3, 0))
    timer.lap("crop")
    counts = {"input": len(points), "valid": int(np.count_nonzero(valid)),
              "cropped": raw_inside, "voxels": voxels, "filtered": centres.shape[1]}
    sample, _ = _view_sample(points, level.transform, optical_depth)
    frame = _Survivors(centres, _footprint_fraction(sample, config), counts, level)
    return _fit_rows(frame, config, timer, None)
