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

Steps 4 onward live in core.inner_borders. baseline_fit follows the paper's literal order
with Open3D (voxel and statistical filter of the whole cloud, then crop) and shares steps 4
onward; the bench compares the two.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.core.inner_borders import RowFitResult, _fit_rows, _Levelling, _Survivors
from vineyard_nav.core.porosity import PLANNING_MIN_RETURNS, porous_vegetation
from vineyard_nav.core.row_fitter_config import RowFitterConfig
from vineyard_nav.core.sensor_model import SensorModel
from vineyard_nav.core.transforms import transform_points
from vineyard_nav.core.vegetation import traversable, vegetation_voxels
from vineyard_nav.core.visibility import VisibilityConfig, check_view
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
        self.in_row = True  # widths are remembered only in a row (see set_in_row)
        self._slots: np.ndarray | None = None  # scratch for the vegetation test, on demand
        self._ground: GroundPlane | None = None  # last frame's, tried before RANSAC

    def reset(self) -> None:
        """Forget the remembered row width and ground (new row, new vineyard block)."""
        self.last_row_width = None
        self._ground = None

    def set_in_row(self, in_row: bool) -> None:
        """Whether the rover is in a row or in a headland turn (the supervisor's phase).
        Each change forgets the remembered width, and none is remembered in a turn: the
        width holds a border seen through a gap to the near row, and one from the turn's
        passing views or from the last row would hold the next lane's to the wrong width."""
        if in_row != self.in_row:
            self.last_row_width = None
        self.in_row = in_row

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
        if self.in_row and _rememberable(result, self.config):
            self.last_row_width = result.row_width
        if self.config.traversable_vegetation:
            result = self._without_vegetation(result, cropped, colours, points, level,
                                              optical_depth)
        return result

    def _without_vegetation(self, result: RowFitResult, cropped: CroppedKeys,
                            colours: np.ndarray | None, points: np.ndarray,
                            level: _Levelling, optical_depth: bool) -> RowFitResult:
        """The result with the obstacle points of low vegetation removed: green columns
        (with colours) and clusters the rays see through (core.porosity), as the guard."""
        obstacles = result.obstacle_points
        if not len(obstacles):
            return result
        config = self.config
        keys = self._lattice.keys_of(obstacles)
        columns = self._lattice.columns(keys)
        drop = self._porous(keys, columns, obstacles[:, 2], cropped, points, level,
                            optical_depth)
        if colours is not None and len(np.asarray(colours).reshape(-1)) == len(points):
            colours = np.asarray(colours).reshape(-1)
            if self._slots is None and self._lattice.cells <= MAX_DENSE_VOXELS:
                self._slots = np.full(self._lattice.cells, -1, dtype=np.int32)
            voxel_green = vegetation_voxels(keys, cropped.keys, colours[cropped.indices],
                                            self._slots)
            drop |= traversable(columns, obstacles[:, 2], voxel_green,
                                config.vegetation_excess_green, config.vegetation_max_height)
        counts = {**result.stage_counts, "vegetation_points": int(np.count_nonzero(drop)),
                  "obstacle_points": int(len(obstacles) - np.count_nonzero(drop))}
        return replace(result, obstacle_points=obstacles[~drop], stage_counts=counts)

    def _porous(self, keys: np.ndarray, columns: tuple[np.ndarray, np.ndarray],
                heights: np.ndarray, cropped: CroppedKeys, points: np.ndarray,
                level: _Levelling, optical_depth: bool) -> np.ndarray:
        """Which obstacle voxels are porous vegetation, judged on a stride sample of the
        whole frame (the returns behind a weed lie outside the crop)."""
        config = self.config
        if config.vegetation_porosity > 1.0:
            return np.zeros(len(keys), dtype=bool)
        if optical_depth:
            origin = level.transform[:3, 3]
        elif self.sensor is not None:
            origin = (level.levelling @ np.append(self.sensor.position, 1.0))[:3]
        else:
            return np.zeros(len(keys), dtype=bool)  # no sensor origin: no rays to follow
        order = np.argsort(keys)
        found = np.minimum(np.searchsorted(keys[order], cropped.keys), len(keys) - 1)
        point_voxel = np.full(len(points), -1, dtype=np.int64)
        hit = keys[order][found] == cropped.keys
        point_voxel[cropped.indices[hit]] = order[found[hit]]
        stride = max(1, len(points) // POROSITY_SAMPLE)
        sample = np.asarray(points[::stride], dtype=np.float32)
        voxel = point_voxel[::stride]
        valid = np.isfinite(sample).all(axis=1)
        if optical_depth:
            valid &= sample[:, 2] > 0.0
        matrix = level.transform
        frame = matrix[:3, :3].astype(np.float32) @ sample[valid].T
        frame += matrix[:3, 3].astype(np.float32)[:, None]
        return porous_vegetation(columns, heights, np.ones(len(keys), dtype=bool),
                                 voxel[valid], frame, origin, config.vegetation_max_height,
                                 config.vegetation_porosity,
                                 min_returns=PLANNING_MIN_RETURNS)[0]


# Returns the porosity test follows at most: as many as the collision guard's.
POROSITY_SAMPLE = 40_000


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


# [m] Row each border must rest on for a fit's width to be remembered: the widths of a
# headland turn's passing views (a hedge at an angle, two end plants) rest on less.
REMEMBER_EXTENT = 1.5


def _rememberable(result: RowFitResult, config: RowFitterConfig) -> bool:
    """Whether a fit's width is the row's: two sides seen, each along REMEMBER_EXTENT of
    row, and wide enough for the rover (2 safety_margin). The remembered width synthesises
    missing sides and holds the borders to the near row through gaps (core.inner_borders),
    so a narrow width from a passing view would squeeze the next lanes."""
    if result.status is not RowStatus.OK or result.row_width is None:
        return False
    if result.row_width < 2.0 * config.safety_margin:
        return False
    return all(len(cells) and float(np.ptp(cells[:, 0])) >= REMEMBER_EXTENT
               for cells in (result.left_border_cells, result.right_border_cells))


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
