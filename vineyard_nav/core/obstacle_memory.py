"""Obstacle points the camera no longer sees, kept while the rover passes them.

A D455 measures nothing nearer than about 0.4 m, and a rover parked at the safety margin R
from a box has the box inside that range: without memory the obstacle vanishes from
row/obstacles and the NMPC drives on into it. The memory moves remembered points with the
rover's own commands (no localisation) and drops them once the camera should see them again,
once they are behind the rover, once the dead-reckoned travel makes them a guess, or once
the rover has stood before them, unable to check, for max_standing seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from vineyard_nav.core.free_space import objects_seen_through, seen_through
from vineyard_nav.core.pose import to_frame
from vineyard_nav.core.row_fitting import RowFitResult
from vineyard_nav.core.settings import check_settings, setting


@dataclass(frozen=True, slots=True)
class ObstacleMemoryConfig:
    """What ObstacleMemory keeps, and the camera frustum that decides what it cannot see."""

    enabled: bool = setting(
        True, "Keep obstacle points that left the camera's view because the rover came too "
        "close (inside the minimum range, or beside the rover out of the field of view), "
        "moved with the commands actually sent, until the rover has passed them.")
    horizontal_fov_deg: float = setting(
        87.0, "Horizontal field of view of the depth camera [deg] (D455: 87).",
        minimum=10.0, maximum=170.0)
    vertical_fov_deg: float = setting(
        58.0, "Vertical field of view of the depth camera [deg] (D455: 58).",
        minimum=10.0, maximum=170.0)
    min_range: float = setting(
        0.4, "Minimum depth [m] the camera measures (D455: about 0.4; check the real "
        "camera's min-Z at the resolution used); nearer surfaces give no points at all, so "
        "an obstacle close ahead simply vanishes.", minimum=0.05, maximum=3.0)
    remember_within: float = setting(
        1.5, "Obstacle points nearer than this ahead of base_link [m] are remembered; "
        "farther ones will be seen again on the way in.", minimum=0.1, maximum=10.0)
    forget_behind: float = setting(
        0.6, "A remembered point this far behind base_link [m] has been passed and is dropped "
        "(beyond the tail of a Husky plus a margin).", minimum=0.05, maximum=5.0)
    lateral_reach: float = setting(
        1.5, "A remembered point further than this to either side [m] is dropped.",
        minimum=0.1, maximum=10.0)
    max_travel: float = setting(
        3.0, "A remembered point is dropped after the rover has moved this far [m] since it "
        "was last seen: the motion is integrated from commands and drifts.",
        minimum=0.1, maximum=20.0)
    max_standing: float = setting(
        3.0, "A remembered point is dropped after the rover has stood still this long [s] "
        "since it was last seen: the memory exists to pass an obstacle, and a rover that "
        "stands before an unseen one cannot tell a crate from a worker who has walked away "
        "(the collision guard, with its own memory checked by its rays, stays the safety "
        "net).", minimum=0.1, maximum=600.0)
    standing_speed: float = setting(
        0.05, "Below this speed [m/s] between two frames the rover counts as standing for "
        "max_standing.", minimum=0.0, maximum=1.0)
    command_timeout: float = setting(
        1.0, "Without a command for this long [s] the rover's motion is unknown and the "
        "memory is cleared rather than guessed.", minimum=0.05, maximum=10.0)

    def validate(self) -> None:
        """Raise ValueError naming the first field outside its setting."""
        check_settings(self)


class ObstacleMemory:
    """Obstacle points of earlier frames that the camera cannot see any more.

    A D455 measures nothing nearer than about 0.4 m, and a rover parked at the safety margin
    from a box has the box inside that range: without memory the obstacle vanishes from
    row/obstacles and the planner drives on into it. Each frame the remembered points are
    moved by the rover's motion since the previous frame (from the commands sent; no
    localisation), those the camera should see again are dropped (the new frame is the
    truth there), and the frame's near obstacle points are remembered.

    Points are (K, 3) in the rover frame of the latest frame; heights are kept as seen.
    """

    MAX_POINTS = 4000
    DEDUPLICATION_CELL = 0.01
    # The frame is thinned to this many points for the rays through remembered points.
    CARVING_POINTS = 40_000

    def __init__(self, camera_to_base_optical: np.ndarray,
                 config: ObstacleMemoryConfig | None = None) -> None:
        self.config = config or ObstacleMemoryConfig()
        self.config.validate()
        self._base_to_optical = np.linalg.inv(np.asarray(camera_to_base_optical, float))
        self._tan_h = math.tan(math.radians(0.5 * self.config.horizontal_fov_deg - 2.0))
        self._tan_v = math.tan(math.radians(0.5 * self.config.vertical_fov_deg - 2.0))
        self.points = np.zeros((0, 3))
        # Per point since it was last seen: metres travelled and seconds stood still.
        self._ages = np.zeros((0, 2))
        self._stamp: float | None = None

    def reset(self) -> None:
        self.points = np.zeros((0, 3))
        self._ages = np.zeros((0, 2))
        self._stamp = None

    def visible(self, points: np.ndarray) -> np.ndarray:
        """Which (K, 3) rover-frame points lie well inside the camera's view (2 deg and 5 cm
        in from its edges), where a frame without them means they are gone."""
        points = np.asarray(points, float).reshape(-1, 3)
        optical = points @ self._base_to_optical[:3, :3].T + self._base_to_optical[:3, 3]
        depth = optical[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inside = ((np.abs(optical[:, 0]) <= self._tan_h * depth)
                      & (np.abs(optical[:, 1]) <= self._tan_v * depth))
        return (depth >= self.config.min_range + 0.05) & inside

    def update(self, observed: np.ndarray, motion: tuple[float, float, float] | None,
               remember: bool = True, frame_optical: np.ndarray | None = None,
               stamp: float | None = None) -> np.ndarray:
        """The frame's obstacle points plus the remembered ones it cannot see.

        motion: the rover's pose now in its frame at the previous update (x, y, yaw), or
        None when unknown (the memory is cleared). remember=False moves the memory without
        adding this frame's points (a frame without a row, whose voxels are not obstacles).
        frame_optical: the frame's valid points in the camera's optical frame; a remembered
        object the rays now see past (a worker who stepped out of the lane) is dropped, so
        a cleared lane is driven on again. stamp: the frame's time [s], from which the time
        stood still is counted (None: not counted).
        """
        observed = np.asarray(observed, float).reshape(-1, 3)
        if not self.config.enabled or motion is None:
            self.reset()
            self._stamp = stamp
            return observed
        config = self.config
        moved = to_frame(self.points, motion)
        step = math.hypot(motion[0], motion[1])
        elapsed = (stamp - self._stamp if stamp is not None and self._stamp is not None
                   else 0.0)
        self._stamp = stamp
        stood = elapsed if elapsed > 0.0 and step <= config.standing_speed * elapsed else 0.0
        ages = self._ages + np.array([step, stood])
        keep = ((moved[:, 0] >= -config.forget_behind)
                & (np.abs(moved[:, 1]) <= config.lateral_reach)
                & (ages[:, 0] <= config.max_travel) & (ages[:, 1] <= config.max_standing)
                & ~self.visible(moved))
        if frame_optical is not None and len(frame_optical) and np.any(keep):
            keep &= ~self._seen_past(moved, frame_optical)
        kept, ages = moved[keep], ages[keep]
        fresh = observed[observed[:, 0] <= config.remember_within] if remember else observed[:0]
        points = np.concatenate([fresh, kept])
        ages = np.concatenate([np.zeros((len(fresh), 2)), ages])
        # One point per 1 cm cell, the freshest: a rover standing before a box otherwise adds
        # the same voxels every frame until MAX_POINTS, and the NMPC pays for each. A moving
        # rover shifts its old copies by more than that per frame, so they all stay.
        cells = np.floor(points / self.DEDUPLICATION_CELL).astype(np.int64)
        key = (cells[:, 0] << 42) ^ ((cells[:, 1] & 0x1FFFFF) << 21) ^ (cells[:, 2] & 0x1FFFFF)
        first = np.sort(np.unique(key, return_index=True)[1])
        points, ages = points[first], ages[first]
        if len(points) > self.MAX_POINTS:  # nearest first: those matter to the next plan
            order = np.argsort(np.hypot(points[:, 0], points[:, 1]))[: self.MAX_POINTS]
            points, ages = points[order], ages[order]
        self.points, self._ages = points, ages
        return np.concatenate([observed, kept])

    def _seen_past(self, points: np.ndarray, frame_optical: np.ndarray) -> np.ndarray:
        """Which remembered points belong to an object the frame's rays see past."""
        frame = np.asarray(frame_optical, dtype=np.float32).reshape(-1, 3)
        frame = frame[:: max(1, len(frame) // self.CARVING_POINTS)]
        frame = frame[np.isfinite(frame).all(axis=1) & (frame[:, 2] > 0.0)]
        # Optical (z forward, x right, y down) to the camera's body axes (x forward, z up).
        frame_body = np.column_stack([frame[:, 2], -frame[:, 0], -frame[:, 1]])
        optical = points @ self._base_to_optical[:3, :3].T + self._base_to_optical[:3, 3]
        remembered_body = np.column_stack([optical[:, 2], -optical[:, 0], -optical[:, 1]])
        with np.errstate(divide="ignore", invalid="ignore"):
            testable = ((optical[:, 2] > 0.0)
                        & (np.abs(optical[:, 0]) <= self._tan_h * optical[:, 2])
                        & (np.abs(optical[:, 1]) <= self._tan_v * optical[:, 2]))
        through = seen_through(remembered_body, frame_body)
        return objects_seen_through(points, through, testable)

    def remembered(self, result: RowFitResult, motion: tuple[float, float, float] | None,
                   frame_optical: np.ndarray | None = None,
                   stamp: float | None = None) -> RowFitResult:
        """A frame's result with the remembered points it cannot see added to its obstacles.

        A frame without a lane only moves the memory (its voxels are not obstacles) and is
        returned as it was. frame_optical: see update().
        """
        has_lane = result.status.has_lane
        obstacles = self.update(
            result.obstacle_points if has_lane else np.zeros((0, 3)), motion, has_lane,
            frame_optical, stamp)
        if not has_lane:
            return result
        counts = {**result.stage_counts,
                  "remembered_obstacles": len(obstacles) - len(result.obstacle_points)}
        return replace(result, obstacle_points=obstacles, stage_counts=counts)
