"""The NMPC controller's whole decision, apart from ROS: a row frame in, a command out.

A camera frame describes the row where the rover was when the frame was taken. Before the
NMPC plans from it, the lane, borders and obstacles are moved to where the rover is now
(dead reckoning on the commands really applied since), and the lines are blended with the
tracked estimate so one noisy fit does not jerk the plan. On a bend the lines are bent
again, by the row's curvature measured from how the tracked lane turns per metre driven.
The node and the lock-step evaluation both call this, so what is tuned offline is what runs
on the rover.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.geometry import Lane
from vineyard_nav.core.lane_tracking import (
    LaneTracker,
    LaneTrackerConfig,
    lane_in_frame,
)
from vineyard_nav.core.nmpc_config import FallbackKind, NmpcConfig, NmpcResult
from vineyard_nav.core.nmpc_controller import NmpcController
from vineyard_nav.core.odometry import Odometer
from vineyard_nav.core.pose import to_frame
from vineyard_nav.core.row_consistency import ROW_MAX_CURVATURE
from vineyard_nav.core.row_curvature import RowBendEstimator, tangents_at_origin
from vineyard_nav.core.row_fitter_config import RowFitterConfig

# Where the row fitter's lines touch its curved borders [m]: what the lines are tangents at.
TANGENT_DEPTH: float = RowFitterConfig.__dataclass_fields__["tangent_distance"].default

# A frame older than this is not moved by dead reckoning: the history would be a guess.
MAX_COMPENSATED_DELAY = 1.0


@dataclass(frozen=True)
class RowFrameInput:
    """One joined row frame in base_link at `stamp` (seconds, the camera's clock)."""

    lane: Lane
    borders: Lane | None
    obstacles: np.ndarray  # (M, 2) or (M, 3) points; only x, y are used
    stamp: float
    seen_length: float | None = None  # stretch of row the lines rest on [m]


class RowFollower:
    """Delay compensation + lane tracking + NMPC, with the state they share."""

    def __init__(self, nmpc: NmpcConfig, tracker: LaneTrackerConfig | None = None,
                 compensate_delay: bool = True) -> None:
        self.controller = NmpcController(nmpc)
        self.compensate_delay = compensate_delay
        self.lane_tracker = LaneTracker(tracker)
        self.border_tracker = LaneTracker(tracker)
        self.motion = Odometer()
        self.bend_estimator = RowBendEstimator(nmpc.curvature_window, ROW_MAX_CURVATURE)
        self.applied: tuple[float, float] = (0.0, 0.0)
        self.tracked_time: float | None = None
        self.last_step: float | None = None

    @property
    def config(self) -> NmpcConfig:
        return self.controller.config

    def note_applied(self, time: float, linear: float, angular: float) -> None:
        """A command the robot was really sent at `time` (the supervisor's stamp)."""
        self.applied = (linear, angular)
        self.motion.add_command(time, linear, angular)

    def note_odometry(self, time: float, linear: float, angular: float) -> str | None:
        """The base's measured body twist at `time`; the reason it was refused, or None."""
        return self.motion.add_odometry(time, linear, angular)

    def reset(self, keep_tracks: bool = False) -> None:
        """Forget the plan, and the tracked lines unless keep_tracks.

        A frame without a row (the statuses flicker at a row end) keeps the tracks: they
        time out on their own, and restarting from the next short-based fit is what swings
        the rover. Stale input forgets everything.
        """
        self.controller.reset()
        self.last_step = None
        if not keep_tracks:
            self.lane_tracker.reset()
            self.border_tracker.reset()
            self.bend_estimator.reset()
            self.tracked_time = None

    def step(self, frame: RowFrameInput, now: float) -> NmpcResult:
        """Plan from `frame` at time `now` (same clock as the stamps); a stop while the
        tracker has lost the lane (fits inconsistent with the row for too long)."""
        elapsed = None if self.last_step is None else min(max(now - self.last_step, 0.0), 0.5)
        self.last_step = now
        lane, borders, obstacles = self._current_row(frame, now)
        if lane is None:
            self.controller.reset()
            return lane_lost_stop(self.config.horizon)
        bend = self.bend_estimator.bend(lane.middle.slope)
        if bend:
            lane = tangents_at_origin(lane, bend, TANGENT_DEPTH)
            borders = tangents_at_origin(borders, bend, TANGENT_DEPTH) if borders else None
        return self.controller.step(lane, borders, obstacles, previous_command=self.applied,
                                    elapsed=elapsed, bend=bend)

    def _current_row(self, frame: RowFrameInput, now: float
                     ) -> tuple[Lane | None, Lane | None, np.ndarray]:
        lane, borders = frame.lane, frame.borders
        obstacles = np.asarray(frame.obstacles, dtype=float)
        obstacles = obstacles[:, :2] if obstacles.ndim == 2 else np.zeros((0, 2))
        if self.compensate_delay:
            delay = (self.motion.motion(frame.stamp, now)
                     if 0.0 < now - frame.stamp < MAX_COMPENSATED_DELAY else (0.0, 0.0, 0.0))
            lane = lane_in_frame(lane, delay)
            borders = lane_in_frame(borders, delay) if borders is not None else None
            if len(obstacles):
                obstacles = to_frame(obstacles, delay)
        moved = (0.0, 0.0, 0.0)
        if self.tracked_time is not None:
            moved = self.motion.motion(self.tracked_time, now)
            elapsed = now - self.tracked_time
            self.lane_tracker.predict(moved, elapsed)
            self.border_tracker.predict(moved, elapsed)
        self.tracked_time = now
        tracked = self.lane_tracker.update(lane, frame.seen_length)
        self.bend_estimator.add(now, moved, tracked.middle.slope if tracked else None)
        if borders is not None:
            borders = self.border_tracker.update(borders, frame.seen_length)
        return tracked, borders, obstacles


def lane_lost_stop(horizon: int) -> NmpcResult:
    """The answer while the lane is lost: stand still, as for a frame without a row."""
    return NmpcResult(command=(0.0, 0.0), trajectory=np.zeros((horizon + 1, 3)),
                      status="lane lost: fits inconsistent with the tracked row",
                      success=False, iterations=0, solve_time=0.0, fallback=FallbackKind.STOP)
