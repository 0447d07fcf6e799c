"""One frame through the offline pipeline: the row fit, then the NMPC step on its lane, wired
as the row_detector and nmpc_controller nodes wire them, and the frame's record."""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from vineyard_nav.core.geometry import Lane
from vineyard_nav.core.row_fitting import RowFitResult
from vineyard_nav.core.transforms import is_optical_frame, transform_points
from vineyard_nav.tools.bags.bag_io import BadFrame, Frame
from vineyard_nav.tools.replay.extrinsics import Extrinsics
from vineyard_nav.tools.replay.settings import Settings

# The time between frames the NMPC shifts its warm start by, clamped: a gap in the
# recording counts as at most this long [s].
MAX_ELAPSED = 0.5


def _line(line) -> tuple[float | None, float | None]:
    return (None, None) if line is None else (float(line.slope), float(line.intercept))


@dataclass(frozen=True, slots=True)
class Fitted:
    """A frame after the row fit, waiting for its NMPC step."""

    frame: Frame
    result: RowFitResult
    matrix: np.ndarray  # the frame's points into the fitter's frame
    seconds: float


class FrameProcessor:
    """Row fit then NMPC step per frame, wired as row_detector and nmpc_controller wire them."""

    def __init__(self, settings: Settings, extrinsics: Extrinsics) -> None:
        self.fitter = settings.row_fitter()
        self.controller = settings.nmpc_controller()
        self.extrinsics = extrinsics
        self.base_frame = settings.detector["base_frame"]
        self.command = (0.0, 0.0)
        self.previous_stamp: float | None = None

    def fit(self, frame: Frame) -> tuple[RowFitResult, np.ndarray]:
        """The fit and the transform taking the frame's points into the fitter's frame."""
        if frame.frame_id == self.base_frame:
            return self.fitter.fit(frame.points), np.eye(4)
        matrix, _ = self.extrinsics.matrix(frame.frame_id)
        if is_optical_frame(frame.frame_id):
            return self.fitter.fit_camera(frame.points, matrix), matrix
        # A lidar's own z <= 0 is not "no depth": transform first, then fit in base_link.
        return self.fitter.fit(transform_points(frame.points, matrix)), matrix

    def fit_timed(self, frame: Frame) -> Fitted:
        start = time.perf_counter()
        result, matrix = self.fit(frame)
        return Fitted(frame, result, matrix, time.perf_counter() - start)

    def fitted(self, items: Iterable[Frame | BadFrame]) -> Iterator[Fitted | BadFrame]:
        """The fit stage on its own, so that it can run a frame ahead of the NMPC; bad frames
        pass through in their place."""
        for item in items:
            yield item if isinstance(item, BadFrame) else self.fit_timed(item)

    def control(self, fitted: Fitted) -> tuple[dict[str, Any], RowFitResult, Any, np.ndarray]:
        """The NMPC step on a fitted frame, and the frame's record."""
        frame, result = fitted.frame, fitted.result
        start = time.perf_counter()
        step = None
        if result.status.has_lane and result.lane is not None:
            elapsed = None
            if self.previous_stamp is not None:
                elapsed = min(max(frame.stamp - self.previous_stamp, 0.0), MAX_ELAPSED)
            borders = Lane(result.left_border, result.right_border)
            step = self.controller.step(result.lane, borders, result.obstacle_points[:, :2],
                                        previous_command=self.command, elapsed=elapsed)
            self.command = step.command
        else:
            self.controller.reset()
            self.command = (0.0, 0.0)
        self.previous_stamp = frame.stamp
        done = time.perf_counter()
        record = self._record(frame, result, step, fitted.seconds, done - start)
        return record, result, step, fitted.matrix

    def _record(self, frame: Frame, result: RowFitResult, step, fit_seconds: float,
                nmpc_seconds: float) -> dict[str, Any]:
        lane = result.lane
        left, right = _line(result.left_border), _line(result.right_border)
        lane_left, lane_right = _line(lane.left if lane else None), _line(
            lane.right if lane else None)
        record: dict[str, Any] = {
            "index": frame.index, "stamp": round(frame.stamp, 6),
            "log_time": frame.log_time * 1e-9, "points": len(frame.points),
            "status": result.status.value, "synthesised_side": result.synthesised_side or "",
            "left_slope": left[0], "left_intercept": left[1],
            "right_slope": right[0], "right_intercept": right[1],
            "lane_left_slope": lane_left[0], "lane_left_intercept": lane_left[1],
            "lane_right_slope": lane_right[0], "lane_right_intercept": lane_right[1],
            "row_width": result.row_width, "obstacle_count": len(result.obstacle_points)
            if result.status.has_lane else 0,
            "v": self.command[0], "omega": self.command[1],
            "nmpc_status": step.status if step else "no_lane",
            "nmpc_success": bool(step.success) if step else False,
            "nmpc_fallback": step.fallback.value if step else "",
            "solve_ms": step.solve_time * 1e3 if step else None,
            "read_ms": frame.read_seconds * 1e3, "fit_ms": fit_seconds * 1e3,
            "nmpc_ms": nmpc_seconds * 1e3,
            "frame_ms": (frame.read_seconds + fit_seconds + nmpc_seconds) * 1e3,
        }
        record.update({f"stage_{name}_ms": seconds * 1e3
                       for name, seconds in result.stage_times.items() if name != "total"})
        return record
