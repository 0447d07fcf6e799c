"""Settings of the row fitter (the paper's thresholds and this pipeline's own), validated."""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

from vineyard_nav.core.geometry import LaneMode
from vineyard_nav.core.row_curvature import CurveFitSettings, bend_penalty
from vineyard_nav.core.settings import check_settings, setting
from vineyard_nav.core.voxel_filter import CropBox, GroundSearch

# The grid and lattice are allocated per frame; beyond this many 2D cells the region of
# interest or resolution is a configuration mistake rather than a vineyard.
MAX_GRID_CELLS = 4_000_000


@dataclass(frozen=True, slots=True)
class RowFitterConfig:
    """Parameters of the row fitter; defaults are the paper's values where it gives them."""

    voxel_size: float = setting(
        0.05, "r_v [m], voxel resolution of the down-sampling (paper 0.05): evens out the "
        "density between near and far points and bounds the work of every later stage.",
        minimum=0.01, maximum=0.5)
    z_min: float = setting(
        0.15, "z_th,min [m], lower height threshold (paper 0.15): removes ground and short "
        "grass. Measured from the fitted ground when ground_levelling is on, else base_link.",
        minimum=-1.0, maximum=3.0)
    z_max: float = setting(
        2.0, "z_th,max [m], upper height threshold (paper 2.0): removes sky noise and the "
        "overhead canopy of pergola vineyards, which would otherwise close the row.",
        minimum=0.1, maximum=5.0)
    min_point_fraction: float = setting(
        0.2, "f_points (paper 0.2): when less than this share of the points seen over the "
        "crop's footprint (ahead, within the lateral range, below z_max) stands in the height "
        "band and the two borders do not both fit, the view is empty (end of row, open "
        "field): EMPTY_VIEW; bare winter rows and wide lanes are mostly ground yet fit. "
        "Over the footprint "
        "rather than the whole frame, so a 360-degree lidar's points behind the rover do not "
        "empty a view of both rows; a frame that cannot see at all is BLIND instead.",
        minimum=0.0, maximum=1.0)
    safety_margin: float = setting(
        0.3, "R [m], margin moved inward from each lane line for the rover's body and errors "
        "(paper 0.3 Jackal, 0.4 Husky).", minimum=0.0, maximum=2.0)
    lane_mode: LaneMode = setting(
        LaneMode.CENTRE, "Drive in the whole row (centre) or in its left or right half, for "
        "robots meeting in opposite directions (the paper's optional half-row lane).")
    max_line_angle_deg: float = setting(
        60.0, "A border steeper than this to the rover's x axis [deg] means the rover faces "
        "across the row: NEAR_PERPENDICULAR, the paper's trigger for the fallback recovery. "
        "60 keeps the headings the NMPC realigns by itself (10-30 degrees) and flags a row "
        "seen at 90 degrees with a wide margin.", minimum=1.0, maximum=89.0)
    x_min: float = setting(
        0.0, "Near end of the region of interest ahead of base_link [m].",
        minimum=-1.0, maximum=10.0)
    x_max: float = setting(
        6.0, "Far end of the region of interest [m]: the D455's useful range; farther depth "
        "noise (0.002 z^2) exceeds the border tolerance.", minimum=0.5, maximum=20.0)
    lateral_half_range: float = setting(
        3.5, "|y| limit of the region of interest [m]: holds both borders of a 4 m pergola row "
        "with the rover 1.5 m off its centre.", minimum=0.5, maximum=10.0)
    grid_resolution: float = setting(
        0.05, "Cell size of the 2D occupancy grid [m]. Equal to voxel_size, voxels project "
        "exactly onto cells; coarser merges sparse canopy, finer only adds cells.",
        minimum=0.01, maximum=0.5)
    noise_neighbours: int = setting(
        20, "k of the k-NN noise filter. The fast path counts lattice neighbours in the "
        "smallest box whose in-plane ring holds k voxels (k=20: 5x5x5; at most 48, a 7x7 "
        "in-plane neighbourhood); the baseline runs Open3D's statistical filter with this k.",
        minimum=1, maximum=48)
    noise_std_ratio: float = setting(
        2.0, "Statistical k-NN test: voxels beyond mean + ratio * std of the neighbour "
        "statistic are noise (flying pixels at depth edges, dust, rain); a huge ratio keeps "
        "every voxel.", minimum=0.1, maximum=1.0e6)
    min_border_cells: int = setting(
        6, "Fewest x slices (cells) a border line must rest on; sparse posts every ~1 m over "
        "6 m still give 6-12.", minimum=2, maximum=100)
    min_border_extent: float = setting(
        0.5, "Shortest x extent [m] of a border's cells: shorter runs give no usable slope.",
        minimum=0.05, maximum=10.0)
    border_tolerance: float = setting(
        0.1, "Half-width [m] of the band of cells accepted on a border line: wider than the "
        "cell quantisation and foliage roughness, narrower than an obstacle or a gap's view "
        "of the next row, which are then rejected as outliers.", minimum=0.01, maximum=1.0)
    curved_borders: bool = setting(
        True, "Fit the two borders as parallel parabolas y = b_i + a x + c x^2 (shared slope "
        "and bend) instead of straight lines: over 6 m a straight line misses a 12 m radius "
        "row by 0.25 m at the rover. The lines handed on are their tangents at "
        "tangent_distance.")
    tangent_distance: float = setting(
        0.4, "x [m] at which the curved borders' tangents are taken for the lane and border "
        "lines: the middle of the NMPC's reach (v_max N dt / 2 = 0.4 * 20 * 0.1 / 2), where a "
        "straight lane best matches the curve over the plan.", minimum=0.0, maximum=10.0)
    curvature_prior: float = setting(
        0.05, "Prior spread of the row curvature 1/R [1/m] (a Gaussian on the bend, fitted as "
        "a ridge): a fit on many cells along 6 m follows any real bend, while one on few cells "
        "or a short stretch of row stays nearly straight.", minimum=1.0e-4, maximum=1.0)
    min_row_sagitta: float = setting(
        0.15, "Least sagitta [m] (the bend's offset from its chord over the stretch of row "
        "seen) for the curved fit to replace the straight lines; below it the independent "
        "straight fits are kept as they are. A 12 m radius seen over 5 m has 0.26; on "
        "straight rows in closed loop some frames fit bends up to about 0.1 m, and taking "
        "them made straight_1p5 worse (MAE 0.014 -> 0.018 m at 0.1, 0.021 m at 0.05).",
        minimum=0.0, maximum=1.0)
    max_curvature: float = setting(
        0.125, "Largest row curvature 1/R [1/m] a fit may report (8 m radius): tighter bends "
        "are a gap's view of the next row or an obstacle, not a vineyard row.",
        minimum=1.0e-3, maximum=1.0)
    obstacle_clearance: float = setting(
        0.1, "Voxels more than this [m] inside both borders are obstacle points; closer ones "
        "are leaves of the border itself, already constrained by the lane.",
        minimum=0.0, maximum=1.0)
    foliage_band: float = setting(
        0.25, "Shoots hang into the row from the canopy (up to about 0.25 m): voxels less "
        "than this [m] inside a border and higher than foliage_height are taken for them, not "
        "for obstacle points, which would otherwise line both borders. 0 (or anything <= "
        "obstacle_clearance) turns the test off.", minimum=0.0, maximum=1.0)
    border_min_height: float = setting(
        0.45, "Height above ground [m] a grid column's voxels must reach to be a border "
        "cell: vine rows are tall in every column (trunks, cordon, canopy, posts), a cover "
        "crop between the rows (up to about 0.35 m) is not, and its innermost blades "
        "otherwise become the border. Columns below it stay in the grid and the obstacle "
        "test. Trades low hedges for cover crop; re-measure with `vineyard-nav eval "
        "--lockstep --randomised 2 --families cover_crop straight winter gappy`.",
        minimum=0.0, maximum=2.0)
    foliage_height: float = setting(
        0.5, "Height above ground [m] under which nothing in the foliage band is taken for "
        "shoots (the bottom of the canopy): what stands on the ground beside a border (a box, "
        "a post, legs) reaches below it and stays an obstacle.", minimum=0.0, maximum=3.0)
    traversable_vegetation: bool = setting(
        False, "Drop obstacle points that are low, green vegetation (weeds, tall grass) the "
        "rover drives through: every obstacle voxel of their grid column must have a mean "
        "excess-green index of at least vegetation_excess_green and lie below "
        "vegetation_max_height. Needs a coloured cloud; a green object lower than that "
        "height is driven into, so leave it off where such objects stand in the lane.")
    vegetation_excess_green: float = setting(
        0.15, "ExG = 2g - r - b (chromatic coordinates) from which a voxel is vegetation: "
        "leaves and weeds 0.3-0.6, soil, grey, brown, orange and red objects below 0.1.",
        minimum=0.01, maximum=2.0)
    vegetation_max_height: float = setting(
        0.5, "Vegetation reaching this height above the ground [m] is an obstacle even when "
        "green: only what the rover's body pushes through is dropped.",
        minimum=0.0, maximum=2.0)
    # 0.03 trades dry weeds passed (0.02-0.37 within 2 m) against solid objects (0.00-0.01);
    # re-measured by `pytest -q test/unit/test_porosity.py` and the eval's straight family.
    vegetation_porosity: float = setting(
        0.03, "With traversable_vegetation, low vegetation of any colour (dry weeds, straw) "
        "is dropped too when at least this share of the returns inside its silhouette come "
        "from behind it (core.porosity; a crate or a post ends every ray inside its own). "
        "Above 1: off.", minimum=0.0, maximum=1.01)
    nominal_row_width: float = setting(
        1.5, "Inner-border to inner-border width [m] used to synthesise a missing side before "
        "any two-sided fit is remembered (about 1.5 m in the paper's simulated vineyard).",
        minimum=0.5, maximum=10.0)
    remember_row_width: bool = setting(
        True, "Synthesise a missing side from the width of the last two-sided fit on enough "
        "row (state kept by RowFitter, cleared by reset()) instead of the nominal width, and "
        "hold a border seen through a gap to the near row by it (core.inner_borders).")
    min_lane_width: float = setting(
        0.1, "Narrowest lane [m] the safety margin may leave; narrower rows collapse onto "
        "their middle line instead of inverting the lane.", minimum=0.01, maximum=2.0)
    direction_step_deg: float = setting(
        5.0, "Step [deg] of the row-direction search that seeds the border gathering; it is "
        "refined to a quarter step, and the final slope comes from least squares.",
        minimum=0.5, maximum=10.0)
    ground_levelling: bool = setting(
        True, "Fit the ground plane and measure heights from it: a rover rolled or pitched "
        "a few degrees otherwise lifts flat ground above z_min at the sides and far ahead.")
    ground_search_band: float = setting(
        0.6, "Points with |z| below this [m] may be ground: a 5 degree pitch raises flat "
        "ground to 0.52 m at 6 m.", minimum=0.05, maximum=2.0)
    ground_tolerance: float = setting(
        0.05, "Inlier distance [m] of the ground plane fit (ground roughness, depth noise).",
        minimum=0.005, maximum=0.5)
    ground_max_tilt_deg: float = setting(
        10.0, "A ground plane tilted more than this [deg] is refused (no levelling): a rover "
        "cannot drive so tilted, so it is a slope of plants or canopy, not the ground.",
        minimum=0.0, maximum=30.0)
    ground_max_offset: float = setting(
        0.3, "A ground plane further than this [m] from base_link's height is refused: it is "
        "grass tops, a canopy underside or a bank, not the ground under the wheels.",
        minimum=0.0, maximum=2.0)
    ground_min_inliers: int = setting(
        100, "Fewest sampled low points on the ground plane for it to be trusted.",
        minimum=3, maximum=100_000)
    ground_sample_size: int = setting(
        1000, "Low points sampled for the ground fit: plenty for 3 parameters, and cheap.",
        minimum=10, maximum=100_000)
    ground_hypotheses: int = setting(
        48, "RANSAC hypotheses of the ground fit (fixed seed: the fit is repeatable); with "
        "half the low points on the ground, 48 miss it with probability 0.2 %.",
        minimum=1, maximum=1000)

    def __post_init__(self) -> None:
        """Accept the mode's string (a ROS parameter); validate() names a bad one."""
        if isinstance(self.lane_mode, str) and not isinstance(self.lane_mode, LaneMode):
            with contextlib.suppress(ValueError):
                object.__setattr__(self, "lane_mode", LaneMode(self.lane_mode))

    def validate(self) -> None:
        """Raise ValueError naming the first unacceptable field and why."""
        check_settings(self)
        _require("z_max", self.z_max > self.z_min, f"must be > z_min ({self.z_min})")
        _require("border_min_height", self.border_min_height < self.z_max,
                 f"must be < z_max ({self.z_max}), or no column can be a border")
        _require("x_max", self.x_max > self.x_min, f"must be > x_min ({self.x_min})")
        _require("grid_resolution", self.grid_resolution >= self.voxel_size - 1e-12,
                 f"must be >= voxel_size ({self.voxel_size}), or voxels leave holes")
        cells = ((self.x_max - self.x_min) / self.grid_resolution
                 * 2.0 * self.lateral_half_range / self.grid_resolution)
        _require("grid_resolution", cells <= MAX_GRID_CELLS,
                 f"gives {cells:.0f} cells over the region of interest (limit {MAX_GRID_CELLS})")

    @property
    def curve_settings(self) -> CurveFitSettings:
        """The curved fit's band, evidence and prior; the cell noise is half the band."""
        return CurveFitSettings(
            tolerance=self.border_tolerance, min_cells=self.min_border_cells,
            min_extent=self.min_border_extent,
            bend_penalty=bend_penalty(0.5 * self.border_tolerance, self.curvature_prior),
            max_bend=0.5 * self.max_curvature)

    @property
    def crop_box(self) -> CropBox:
        return CropBox(self.x_min, self.x_max, -self.lateral_half_range,
                       self.lateral_half_range, self.z_min, self.z_max)

    @property
    def ground_search(self) -> GroundSearch:
        return GroundSearch(
            band=self.ground_search_band, inlier_tolerance=self.ground_tolerance,
            max_tilt=math.radians(self.ground_max_tilt_deg), max_offset=self.ground_max_offset,
            min_inliers=self.ground_min_inliers, sample_size=self.ground_sample_size,
            hypotheses=self.ground_hypotheses)

    @property
    def grid_shape(self) -> tuple[int, int]:
        return (math.ceil((self.x_max - self.x_min) / self.grid_resolution - 1e-9),
                math.ceil(2.0 * self.lateral_half_range / self.grid_resolution - 1e-9))


def _require(name: str, condition: bool, reason: str) -> None:
    if not condition:
        raise ValueError(f"{name} {reason}")
