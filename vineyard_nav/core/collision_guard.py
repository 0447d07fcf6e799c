"""The collision guard: every command checked against the raw sensor data before the wheels.

The row follower's safety rests on the row fit; the guard's does not. In the role of Nav2's
collision_monitor it takes the raw cloud (camera or lidar), levels it on its own ground
plane, keeps what stands in the rover's height band (minus ground, and minus the low green
vegetation the rover drives through when that is enabled; the band reaches the sensor's top
plus a margin, since the sensor is the rover's highest point), and checks each command's arc
with the rover's footprint: a stop zone (the footprint plus the braking distance at the
commanded speed plus a margin) where the command becomes a stop, and a slow-down zone ahead
of it, scaled with speed, where the command is slowed. A sensor that cannot see (blind), or
a view older than max_frame_age, stops the rover. The guard only ever lowers a command.

Compact clusters that keep moving between views (a worker walking into the lane) are also
checked where they will be over the time the rover needs to stop (core.moving_obstacles).

Points the sensor loses up close (nearer than its minimum range, or beside the rover out of
the field of view) are remembered and moved with the rover's motion until the rays show
the space free again (see free_space), so creeping up to an obstacle does not make it
vanish.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from vineyard_nav.core.collision_guard_config import CollisionGuardConfig
from vineyard_nav.core.footprint_sweep import contact_turning, first_contact
from vineyard_nav.core.free_space import objects_seen_through, seen_through
from vineyard_nav.core.moving_obstacles import (
    MovingObstacle,
    MovingObstacleConfig,
    MovingObstacleTracker,
)
from vineyard_nav.core.porosity import PorousColumns, porous_vegetation
from vineyard_nav.core.pose import to_frame
from vineyard_nav.core.sensor_model import SensorModel, SensorModelConfig
from vineyard_nav.core.vegetation import excess_green, traversable
from vineyard_nav.core.visibility import ViewCheck, VisibilityConfig, check_view
from vineyard_nav.core.voxel_filter import (
    CropBox,
    GroundPlane,
    GroundSearch,
    estimate_ground,
    ground_candidates,
)

Pose = tuple[float, float, float]


class GuardState(StrEnum):
    """What the guard did to the last command."""

    CLEAR = "clear"  # passed as it was
    SLOWING = "slowing"  # something in the slow-down zone: slowed
    STOPPED = "stopped"  # something in the stop zone: zero
    BLIND = "blind"  # the sensor cannot see: zero
    STALE = "stale"  # no recent frame: zero


@dataclass(frozen=True, slots=True)
class GuardView:
    """One frame as the guard sees it: obstacle points (M, 3) in base_link at `stamp`."""

    stamp: float
    obstacles: np.ndarray
    view: ViewCheck
    ground: GroundPlane | None = None
    points: int = 0
    moving: tuple[MovingObstacle, ...] = ()  # obstacles moving on their own, in base_link


@dataclass(frozen=True, slots=True)
class GuardDecision:
    """The command to send and why."""

    linear: float
    angular: float
    state: GuardState
    reason: str = ""
    # Distance along the command's arc to the first contact [m] (inf: none within reach).
    free_distance: float = math.inf
    # Nearest obstacle point to the footprint, in base_link, and its distance [m].
    nearest: tuple[float, float] | None = None
    nearest_distance: float = math.inf
    # Free distance straight ahead of the footprint [m] (inf: nothing within reach): what
    # stands in the rover's way whatever the command.
    ahead: float = math.inf

    @property
    def limited(self) -> bool:
        return self.state is not GuardState.CLEAR


@dataclass
class _Memory:
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    travel: np.ndarray = field(default_factory=lambda: np.zeros(0))


class CollisionGuard:
    """Builds a GuardView per sensor frame (`observe`) and limits commands (`limit`)."""

    def __init__(self, config: CollisionGuardConfig | None = None,
                 sensor: SensorModel | None = None,
                 visibility: VisibilityConfig | None = None,
                 moving: MovingObstacleConfig | None = None) -> None:
        self.config = config or CollisionGuardConfig()
        self.config.validate()
        self.sensor = sensor
        # The sensor's top above its origin: each frame's band reaches the origin's height
        # above that frame's ground plus this and the margin.
        self._sensor_size = (sensor.config if sensor is not None
                             else SensorModelConfig()).top_above_origin
        self.visibility = visibility or VisibilityConfig()
        self.visibility.validate()
        self.view: GuardView | None = None
        self._memory = _Memory()
        self._ground: GroundPlane | None = None
        self._tracker = MovingObstacleTracker(moving)
        config = self.config
        self._porous = PorousColumns(config.voxel_size, config.remember_travel)
        self._box = CropBox(-config.rear_range, config.front_range, -config.lateral_range,
                            config.lateral_range, -1.0, 1.0)
        self._search = GroundSearch(band=0.6, inlier_tolerance=config.ground_tolerance,
                                    max_tilt=math.radians(12.0), max_offset=0.3,
                                    min_inliers=60, sample_size=800, hypotheses=32)

    @property
    def height_band(self) -> tuple[float, float]:
        """The heights above the ground [m] that count, with the sensor at its mount over
        flat ground and base_link on the ground (each frame measures its own)."""
        top = self.sensor.top if self.sensor is not None else None
        return self.config.min_height, self.config.band_top(top)

    def describe_height_band(self) -> str:
        """One line for the start-up log: which heights count and why."""
        low, high = self.height_band
        line = f"collision guard: counting points {low:.2f}-{high:.2f} m above the ground"
        if self.sensor is None:
            return f"{line} (the body's max_height; no sensor model)"
        top = self.sensor.top
        if high > self.config.max_height:
            return (f"{line} (sensor top {top:.2f} m + {self.config.height_margin:.2f} m "
                    f"margin)")
        return (f"{line} (the body's max_height; sensor top {top:.2f} m + "
                f"{self.config.height_margin:.2f} m margin is below it)")

    def reset(self) -> None:
        self.view = None
        self._memory = _Memory()
        self._ground = None
        self._porous.move(None)
        self._tracker.reset()

    # Frames -------------------------------------------------------------------------------
    def observe(self, points_sensor: np.ndarray, sensor_to_base: np.ndarray, stamp: float,
                colours: np.ndarray | None = None, pixels: int | None = None,
                motion: Pose | None = None) -> GuardView:
        """Take one frame: (N, 3) points in the sensor frame (NaN or zero depth invalid),
        the 4x4 sensor-to-base transform, optional PCL-packed colours, the organised
        pixel count (None for an unorganised cloud) and the rover's motion since the
        previous frame (None: unknown, the memory is cleared).

        Coordinates travel as (3, N) float32 blocks, as in the row fitter: a (3, 3) @ (3, N)
        product is ten times faster here than the same (N, 3) @ (3, 3) one.
        """
        config = self.config
        points = np.asarray(points_sensor)
        if points.ndim != 2 or points.shape[1] != 3 or not len(points):
            points = np.zeros((0, 3), np.float32)
        stride = max(1, len(points) // config.max_points)
        sample = np.ascontiguousarray(points[::stride], dtype=np.float32)
        matrix = np.asarray(sensor_to_base, dtype=np.float64)
        ground = estimate_ground(ground_candidates(sample, matrix, self._box, self._search),
                                 self._search, self._ground) if len(sample) else None
        self._ground = ground
        levelling = ground.levelling_matrix() if ground is not None else np.eye(4)
        total = levelling @ matrix
        levelled = total[:3, :3].astype(np.float32) @ sample.T
        levelled += total[:3, 3].astype(np.float32)[:, None]
        finite = np.isfinite(levelled).all(axis=0) & (np.abs(sample).sum(axis=1) > 0.0)
        levelled = levelled[:, finite]
        sample_colours = None
        if colours is not None and len(colours) == len(points):
            sample_colours = np.asarray(colours).reshape(-1)[::stride][finite]
        valid = int(np.count_nonzero(finite)) * stride
        view = check_view(levelled.T, self.sensor, self.visibility, pixels=pixels,
                          stride=stride, valid_points=valid)
        self._porous.move(motion)
        observed = self._obstacles(levelled, sample_colours, total[:3, 3])
        frame_in_sensor = None
        if self.sensor is not None and len(self._memory.points):
            to_sensor = np.linalg.inv(self.sensor.sensor_to_base) @ matrix
            frame_in_sensor = (to_sensor[:3, :3].astype(np.float32) @ sample[finite].T
                               + to_sensor[:3, 3].astype(np.float32)[:, None]).T
        obstacles = self._remember(observed, frame_in_sensor, levelling, motion)
        if view.only_ground_missing and self._occluded_by(obstacles[len(observed):], view):
            # The rays toward the ground end on an obstacle remembered in the blind zone:
            # that obstacle stops the rover, and it is reported as such, not as blindness.
            view = dataclasses.replace(view, blind=False,
                                       reason="view occluded by a remembered obstacle")
        moving = self._tracker.update(obstacles, stamp, motion,
                                      self._at_view_edge(obstacles, levelling))
        self.view = GuardView(stamp, obstacles, view, ground, len(points), moving)
        return self.view

    def _at_view_edge(self, obstacles: np.ndarray, levelling: np.ndarray) -> np.ndarray:
        """Which levelled obstacle points (M, 3) lie where the view cuts an object short:
        at the crop's far end and sides, near the sides of the field of view or inside the
        minimum range (and remembered points, which lie out of view)."""
        config, edge = self.config, 0.15
        x, y = obstacles[:, 0], obstacles[:, 1]
        cut = (x >= config.front_range - edge) | (x <= -config.rear_range + edge)
        cut |= np.abs(y) >= config.lateral_range - edge
        sensor = self.sensor
        if sensor is None or not len(obstacles):
            return cut
        unlevel = np.linalg.inv(levelling)
        in_base = obstacles @ unlevel[:3, :3].T + unlevel[:3, 3]
        return cut | ~sensor.in_view(in_base, inset_deg=2.0, range_inset=edge)

    def _occluded_by(self, remembered: np.ndarray, view: ViewCheck) -> bool:
        """Whether remembered points stand in the sight corridor toward the ground patch."""
        if not len(remembered) or view.patch is None or self.sensor is None:
            return False
        x, y = remembered[:, 0], remembered[:, 1]
        corridor = ((x >= float(self.sensor.position[0])) & (x <= view.patch[1])
                    & (np.abs(y) <= self.visibility.ground_patch_half_width))
        return bool(np.any(corridor))

    def _obstacles(self, levelled: np.ndarray, colours: np.ndarray | None,
                   origin: np.ndarray) -> np.ndarray:
        """Voxel centres (M, 3) of the cells in the height band with enough points, from
        (3, N) levelled points (z is height above the ground) seen from `origin`, the
        sensor's origin levelled: the band's top follows the sensor's height above this
        frame's ground, so it stays the same relative to the sensor on bumps and slopes."""
        config = self.config
        x, y, z = levelled[0], levelled[1], levelled[2]
        band = x >= -config.rear_range
        band &= x < config.front_range
        band &= np.abs(y) < config.lateral_range
        band &= z >= config.min_height
        band &= z < config.band_top(float(origin[2]) + self._sensor_size)
        inside = levelled[:, band]
        if not inside.shape[1]:
            return np.zeros((0, 3))
        cells = np.floor(inside.T / config.voxel_size).astype(np.int64)
        key = (cells[:, 0] << 40) ^ ((cells[:, 1] & 0xFFFFF) << 20) ^ (cells[:, 2] & 0xFFFFF)
        unique, first, inverse, counts = np.unique(key, return_index=True,
                                                   return_inverse=True, return_counts=True)
        keep = counts >= config.min_voxel_points
        centres = (cells[first] + 0.5) * config.voxel_size
        if not config.traversable_vegetation:
            return centres[keep]
        columns = (cells[first][:, 0], cells[first][:, 1])
        point_voxel = np.full(levelled.shape[1], -1, dtype=np.int64)
        point_voxel[band] = inverse.reshape(-1)
        remembered = self._porous.covers(centres[:, :2])
        porous, fresh = porous_vegetation(
            columns, centres[:, 2], keep, point_voxel, levelled, origin,
            config.vegetation_max_height, config.vegetation_porosity, remembered=remembered)
        self._porous.add(centres[fresh, :2])
        if colours is not None and len(colours) == len(band):
            green = np.bincount(inverse, weights=excess_green(colours[band]),
                                minlength=len(unique)) / np.maximum(counts, 1)
            keep &= ~traversable(columns, centres[:, 2], green,
                                 config.vegetation_excess_green, config.vegetation_max_height)
        return centres[keep & ~porous]

    def _remember(self, observed: np.ndarray, frame_in_sensor: np.ndarray | None,
                  levelling: np.ndarray, motion: Pose | None) -> np.ndarray:
        """The frame's obstacles plus remembered ones it cannot see and does not see past.

        frame_in_sensor: the frame's valid points (N, 3) in the sensor's body frame, for the
        rays through the remembered points (None when nothing is remembered).
        """
        config, memory = self.config, self._memory
        if motion is None or self.sensor is None or config.remember_range <= 0.0:
            memory = _Memory()
        elif len(memory.points):
            moved = np.column_stack([to_frame(memory.points[:, :2], motion),
                                     memory.points[:, 2]])
            travel = memory.travel + math.hypot(motion[0], motion[1])
            unlevel = np.linalg.inv(levelling)
            in_base = moved @ unlevel[:3, :3].T + unlevel[:3, 3]
            keep = (travel <= config.remember_travel) & ~self.sensor.in_view(in_base)
            keep &= ~self._inside_body(moved)
            if frame_in_sensor is not None and np.any(keep):
                through = seen_through(self.sensor.into_sensor(in_base), frame_in_sensor)
                keep &= ~objects_seen_through(moved, through,
                                              self.sensor.in_directions(in_base))
            memory = _Memory(moved[keep], travel[keep])
        near = observed[(np.hypot(observed[:, 0], observed[:, 1]) <= config.remember_range)
                        & (np.abs(observed[:, 1]) <= self._memory_half_width)]
        points = np.concatenate([near, memory.points])
        travel = np.concatenate([np.zeros(len(near)), memory.travel])
        # One point per cell, the freshest first: a rover standing still would otherwise
        # add the same cells every frame.
        cells = np.floor(points / config.voxel_size).astype(np.int64)
        key = (cells[:, 0] << 40) ^ ((cells[:, 1] & 0xFFFFF) << 20) ^ (cells[:, 2] & 0xFFFFF)
        first = np.sort(np.unique(key, return_index=True)[1])
        self._memory = _Memory(points[first], travel[first])
        return np.concatenate([observed, memory.points])

    @property
    def _memory_half_width(self) -> float:
        """Points further to the side cannot be reached before they are seen again: the
        footprint's turning circle plus a margin."""
        config = self.config
        corner = math.hypot(max(abs(config.footprint_front), abs(config.footprint_rear)),
                            0.5 * config.rover_width)
        return corner + config.stop_margin + 0.1

    def _inside_body(self, points: np.ndarray) -> np.ndarray:
        config = self.config
        return ((points[:, 0] <= config.footprint_front) & (points[:, 0] >= config.footprint_rear)
                & (np.abs(points[:, 1]) <= 0.5 * config.rover_width))

    # Commands -----------------------------------------------------------------------------
    def limit(self, linear: float, angular: float, now: float,
              motion: Pose | None = None) -> GuardDecision:
        """The command to send at `now` instead of (linear, angular).

        motion: the rover's pose now in its frame at the view's stamp (from odometry or the
        applied commands); None leaves the points where the view saw them.
        """
        if not (math.isfinite(linear) and math.isfinite(angular)):
            return GuardDecision(0.0, 0.0, GuardState.STOPPED, "non-finite command")
        view = self.view
        if view is None or not 0.0 <= now - view.stamp <= self.config.max_frame_age:
            age = "no frame yet" if view is None else f"view {now - view.stamp:.2f} s old"
            return GuardDecision(0.0, 0.0, GuardState.STALE, age)
        if view.view.blind:
            return GuardDecision(0.0, 0.0, GuardState.BLIND, view.view.reason)
        points = view.obstacles[:, :2]
        if motion is not None and len(points):
            points = to_frame(points, motion)
        points = points[~self._inside_body(np.column_stack([points, np.zeros(len(points))]))]
        nearest, nearest_distance = self._nearest(points)
        predicted = self._predicted(view, linear, now, motion)
        if len(predicted):
            points = np.concatenate([points, predicted])
        decision = self._decide(linear, angular, points, nearest, nearest_distance)
        ahead = first_contact(points, 1.0, 0.0, self.config.front_range, self.config)
        return dataclasses.replace(decision, ahead=ahead)

    def _predicted(self, view: GuardView, linear: float, now: float,
                   motion: Pose | None) -> np.ndarray:
        """(K, 2) points in base_link now: the view's moving obstacles swept along their
        velocity over the view's age plus the time to react and stop from `linear`."""
        if not view.moving:
            return np.zeros((0, 2))
        config = self.config
        horizon = min(self._tracker.config.max_prediction,
                      max(0.0, now - view.stamp) + config.reaction_time
                      + abs(linear) / config.deceleration)
        swept = np.concatenate([moving.swept(horizon, config.voxel_size)
                                for moving in view.moving])
        return to_frame(swept, motion) if motion is not None else swept

    def _decide(self, linear: float, angular: float, points: np.ndarray, nearest,
                nearest_distance: float) -> GuardDecision:
        if abs(linear) < 1e-3 and abs(angular) < 1e-3:
            return GuardDecision(0.0, 0.0, GuardState.CLEAR, "", math.inf, nearest,
                                 nearest_distance)
        if linear < -1e-3 and self.sensor is not None and not self.sensor.sees_all_around:
            return GuardDecision(0.0, 0.0, GuardState.STOPPED,
                                 "the sensor cannot see behind the rover", 0.0, nearest,
                                 nearest_distance)
        if abs(linear) < 1e-3:
            return self._rotation(angular, points, nearest, nearest_distance)
        return self._translation(linear, angular, points, nearest, nearest_distance)

    def _translation(self, linear: float, angular: float, points: np.ndarray,
                     nearest, nearest_distance: float) -> GuardDecision:
        """Stop zone: the braking distance at this speed plus the margin; inside it the
        speed drops to what still stops short of the point (zero at the margin). Slow-down
        zone: slowdown_time of travel beyond it; inside it the speed is scaled down."""
        config = self.config
        stop_zone = config.stop_zone(linear)
        slow_zone = config.slowdown_zone(linear)
        free = first_contact(points, linear, angular, slow_zone, config)
        reason = f"obstacle {free:.2f} m along the path"
        if free <= stop_zone:
            scale = config.stopping_speed(free - config.stop_margin) / abs(linear)
        elif free < slow_zone:
            scale = config.slowdown_ratio
        else:
            return GuardDecision(linear, angular, GuardState.CLEAR, "", free, nearest,
                                 nearest_distance)
        scale = min(scale, 1.0)
        if scale * abs(linear) < 0.01:
            return GuardDecision(0.0, 0.0, GuardState.STOPPED, reason, free, nearest,
                                 nearest_distance)
        return GuardDecision(linear * scale, angular * scale, GuardState.SLOWING, reason, free,
                             nearest, nearest_distance)

    def _rotation(self, angular: float, points: np.ndarray, nearest,
                  nearest_distance: float) -> GuardDecision:
        config = self.config
        sweep = (abs(angular) * config.reaction_time
                 + angular * angular / (2.0 * config.angular_deceleration)
                 + math.radians(config.rotation_margin_deg))
        if contact_turning(points, math.copysign(sweep, angular), config):
            return GuardDecision(0.0, 0.0, GuardState.STOPPED,
                                 "obstacle in the footprint's turning sweep", 0.0, nearest,
                                 nearest_distance)
        return GuardDecision(0.0, angular, GuardState.CLEAR, "", math.inf, nearest,
                             nearest_distance)

    def _nearest(self, points: np.ndarray) -> tuple[tuple[float, float] | None, float]:
        """The obstacle point nearest the footprint rectangle and its distance."""
        if not len(points):
            return None, math.inf
        config = self.config
        dx = np.maximum(np.maximum(config.footprint_rear - points[:, 0],
                                   points[:, 0] - config.footprint_front), 0.0)
        dy = np.maximum(np.abs(points[:, 1]) - 0.5 * config.rover_width, 0.0)
        distance = np.hypot(dx, dy)
        index = int(np.argmin(distance))
        return (float(points[index, 0]), float(points[index, 1])), float(distance[index])
