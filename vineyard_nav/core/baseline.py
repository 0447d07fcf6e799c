"""The naive baseline: median of the plant points on each side, proportional steering.

Every accuracy claim of the NMPC stack is judged against this controller, run on the same
worlds and seeds. It is deliberately simple: from one frame, the points 0.2-1.8 m above the
ground and 0.5-4 m ahead; on each side of the rover the median lateral position; the lane
centre is their mean; omega = -k * offset, clamped; constant speed. Heights are measured from
the ground plane fitted exactly as the row fitter fits it (RowFitterConfig's ground search),
so a pitched or rolled rover does not take the ground ahead for plants.

When one side is missing, the centre lies half the last seen lane width from the other side
(or, with no width seen yet, the last offset holds). When both sides are missing the rover
stops, except right after a row was seen: it is the row's end, and the baseline then drives
straight on for row_end_coast metres, as the NMPC stack's supervisor coasts out of a row;
without that the baseline would stop short of every goal placed past the last plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.row_fitting import RowFitterConfig
from vineyard_nav.core.settings import check_settings, setting
from vineyard_nav.core.transforms import transform_points
from vineyard_nav.core.voxel_filter import GroundPlane, estimate_ground, ground_candidates


@dataclass(frozen=True)
class BaselineConfig:
    height_min: float = setting(
        0.2, "Lowest point height above the ground [m] taken for a plant (grass below).",
        minimum=0.0, maximum=3.0)
    height_max: float = setting(
        1.8, "Highest point height above the ground [m] taken for a plant.",
        minimum=0.0, maximum=5.0)
    ahead_min: float = setting(
        0.5, "Nearest point ahead of base_link [m] taken for a plant.", minimum=0.0,
        maximum=10.0)
    ahead_max: float = setting(
        4.0, "Farthest point ahead of base_link [m] taken for a plant.", minimum=0.1,
        maximum=20.0)
    lateral_max: float = setting(
        3.0, "Points further to a side than this [m] belong to other rows and are ignored.",
        minimum=0.1, maximum=10.0)
    min_side_points: int = setting(
        20, "Fewest points on a side for that side to count as seen.", minimum=1,
        maximum=100000)
    gain: float = setting(
        1.0, "k [rad/s per m]: omega = -k * lateral offset from the lane centre.",
        minimum=0.0, maximum=20.0)
    angular_speed_max: float = setting(
        0.5, "omega clamp [rad/s], the NMPC's omega_max.", minimum=0.0, maximum=4.0)
    linear_speed: float = setting(
        0.4, "Constant forward speed [m/s], the NMPC's v_max.", minimum=0.0, maximum=2.0)
    row_end_coast: float = setting(
        2.0, "After a row was seen and both sides vanish, drive straight on this far [m] "
        "(out of the row's end) before stopping; 0 stops at once.", minimum=0.0,
        maximum=20.0)
    ground_levelling: bool = setting(
        True, "Measure heights from the ground plane fitted as the row fitter fits it; off: "
        "from base_link's z.")

    def validate(self) -> None:
        check_settings(self)
        if self.height_max <= self.height_min:
            raise ValueError("height_max must be above height_min")
        if self.ahead_max <= self.ahead_min:
            raise ValueError("ahead_max must be beyond ahead_min")


@dataclass(frozen=True)
class BaselineCommand:
    """One frame's command and what it was computed from (rover frame, metres)."""

    linear: float
    angular: float
    state: str  # both_sides, left_only, right_only, coasting, stopped
    offset: float | None = None  # rover's lateral offset from the lane centre (left > 0)
    left: float | None = None  # median lateral position of the left plants
    right: float | None = None

    @property
    def command(self) -> tuple[float, float]:
        return self.linear, self.angular


def side_medians(points: np.ndarray, config: BaselineConfig
                 ) -> tuple[float | None, float | None]:
    """Median lateral position of the plant points left (y > 0) and right (y < 0), or None
    for a side with fewer than min_side_points; points in the levelled rover frame."""
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    band = ((x >= config.ahead_min) & (x <= config.ahead_max) & (z >= config.height_min)
            & (z <= config.height_max) & (np.abs(y) <= config.lateral_max))
    band &= np.isfinite(y)
    left, right = y[band & (y > 0.0)], y[band & (y < 0.0)]
    return (float(np.median(left)) if len(left) >= config.min_side_points else None,
            float(np.median(right)) if len(right) >= config.min_side_points else None)


class BaselineController:
    """The naive baseline, one command per camera frame."""

    def __init__(self, config: BaselineConfig | None = None) -> None:
        self.config = config or BaselineConfig()
        self.config.validate()
        self._ground_search = RowFitterConfig().ground_search
        self._crop_box = RowFitterConfig().crop_box
        self.reset()

    def reset(self) -> None:
        self.ground: GroundPlane | None = None
        self.last_offset = 0.0
        self.last_width: float | None = None
        self.row_seen = False
        self.lost_since: float | None = None

    def levelled(self, points_camera: np.ndarray, camera_to_base: np.ndarray) -> np.ndarray:
        """The frame's valid points in base_link rotated onto the fitted ground (z: height
        above it), or in base_link when no ground plane is trusted."""
        points = np.asarray(points_camera, dtype=np.float64).reshape(-1, 3)
        points = points[np.all(np.isfinite(points), axis=1)]
        matrix = np.asarray(camera_to_base, dtype=np.float64)
        if self.config.ground_levelling and len(points):
            candidates = ground_candidates(points, matrix, self._crop_box, self._ground_search)
            self.ground = estimate_ground(candidates, self._ground_search, self.ground)
            if self.ground is not None:
                matrix = self.ground.levelling_matrix() @ matrix
        return transform_points(points, matrix)

    def step(self, points_camera: np.ndarray, camera_to_base: np.ndarray,
             stamp: float) -> BaselineCommand:
        """The command for one frame of camera points (any frame camera_to_base maps to
        base_link), captured at stamp [s]."""
        left, right = side_medians(self.levelled(points_camera, camera_to_base), self.config)
        return self.decide(left, right, stamp)

    def decide(self, left: float | None, right: float | None, stamp: float
               ) -> BaselineCommand:
        """The command from the two side medians (None: side not seen)."""
        config = self.config
        if left is None and right is None:
            return self._both_missing(stamp)
        self.lost_since = None
        self.row_seen = True
        if left is not None and right is not None:
            self.last_width = left - right
            centre, state = 0.5 * (left + right), "both_sides"
        elif self.last_width is not None:
            centre = left - 0.5 * self.last_width if left is not None else (
                right + 0.5 * self.last_width)
            state = "left_only" if left is not None else "right_only"
        else:
            centre = -self.last_offset
            state = "left_only" if left is not None else "right_only"
        offset = -centre  # the rover's position relative to the lane centre
        self.last_offset = offset
        angular = float(np.clip(-config.gain * offset, -config.angular_speed_max,
                                config.angular_speed_max))
        return BaselineCommand(config.linear_speed, angular, state, offset, left, right)

    def _both_missing(self, stamp: float) -> BaselineCommand:
        config = self.config
        if not self.row_seen:
            return BaselineCommand(0.0, 0.0, "stopped")
        if self.lost_since is None:
            self.lost_since = stamp
        if (stamp - self.lost_since) * config.linear_speed < config.row_end_coast:
            return BaselineCommand(config.linear_speed, 0.0, "coasting")
        return BaselineCommand(0.0, 0.0, "stopped")
