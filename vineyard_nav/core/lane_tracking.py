"""Ego-motion: carry row geometry from the frame it was seen in to the rover's frame now.

A camera frame is 30-100 ms old when its lane reaches the controller, and the rover has
moved and turned since; and single fits jitter by a few centimetres and degrees. Both are
handled here without localisation, from the motion the rover actually made between two
instants (core.odometry): `LaneTracker` moves the previous estimate into the current frame
and blends it with the new fit (an alpha filter on the line coefficients, which is what a
Kalman filter with constant gains reduces to).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.core.pose import Pose, point_to_frame
from vineyard_nav.core.row_consistency import (
    FULL_EVIDENCE,
    HEADING_WOBBLE_DEG,
    ROW_MAX_CURVATURE,
    ConsistencyLimits,
    RowConsistencyGate,
    Verdict,
)
from vineyard_nav.core.settings import check_settings, setting

# [rad] The turn after which a timed-out track no longer judges fits: a headland turn is a
# half turn, the swing toward a gap at a ragged row end well under a quarter.
REFERENCE_MAX_TURN = 0.5 * math.pi


def line_in_frame(line: Line, pose: Pose) -> Line:
    """The same line seen from a rover at `pose` (x, y, theta in the line's frame)."""
    theta = pose[2]
    angle = math.atan(line.slope) - theta
    if abs(angle) >= 0.5 * math.pi - 1e-3:
        angle = math.copysign(0.5 * math.pi - 1e-3, angle)
    forward, left = point_to_frame(0.0, line.intercept, pose)
    slope = math.tan(angle)
    return Line(slope, float(left - slope * forward))


def lane_in_frame(lane: Lane, pose: Pose) -> Lane:
    return Lane(line_in_frame(lane.left, pose), line_in_frame(lane.right, pose))


@dataclass(frozen=True, slots=True)
class LaneTrackerConfig:
    """How the lane estimate blends new fits, rejects outliers and is forgotten."""

    gain: float = setting(
        0.15, "Weight of a new fit against the motion-compensated estimate (1: no smoothing): "
        "lower gives a smoother omega_std but lags the row, until a row with missing plants "
        "is lost; re-measure with `vineyard-nav eval --lockstep --seeds 1 --scenarios "
        "straight_1p5 curved_1p5 missing_30`.", minimum=0.01, maximum=1.0)
    outlier_distance: float = setting(
        0.2, "A fit this far from the estimate at the rover [m] is an outlier and is not "
        "blended.", minimum=0.01, maximum=2.0)
    outlier_limit: int = setting(
        3, "Outliers in a row that mean the estimate is wrong instead: it restarts from the "
        "fit.", minimum=1, maximum=100)
    timeout: float = setting(
        1.0, "The estimate is forgotten when no fit has come for this long [s].",
        minimum=0.05, maximum=10.0)
    full_evidence_length: float = setting(
        FULL_EVIDENCE, "A fit resting on this much row [m] gets the full gain, a shorter one "
        "less, with the cube of the length: a least-squares slope's variance grows as "
        "1 / L^3, so at the end of a row the last plants barely move the lines.",
        minimum=0.1, maximum=20.0)
    restart_evidence_fraction: float = setting(
        0.5, "An outlier fit counts toward restarting the estimate only on this share of "
        "full_evidence_length: short fits at a row end must not overturn it.",
        minimum=0.0, maximum=1.0)
    consistency_heading_deg: float = setting(
        HEADING_WOBBLE_DEG, "A fit on less than full_evidence_length of row whose row turns "
        "further from the odometry-moved track than this [deg] plus the row's largest bend "
        "(the row fitter's max_curvature) over the metres driven and seen is refused "
        "(core.row_consistency). Lower refuses a short fit's ordinary wobble on a straight "
        "row, higher lets a ragged row end's wrong fit yaw the rover; re-measure with "
        "`vineyard-nav eval --lockstep --seeds 3 --no-baseline --scenarios serpentine_4 "
        "curved_block`.", minimum=0.5, maximum=90.0)
    consistency_hold_distance: float = setting(
        2.0, "Metres of dead reckoning on the track while short fits are refused; past it "
        "the lane is lost and the rover stops until a fit on enough row: about the blind "
        "coast out of a row, over which the odometry's heading holds.",
        minimum=0.0, maximum=20.0)

    def validate(self) -> None:
        """Raise ValueError naming the first field outside its setting."""
        check_settings(self)


def tracker_consistency(tracker: LaneTrackerConfig) -> ConsistencyLimits:
    """The lane tracker's row-consistency limits. The supervisor and the fallback judge a
    short fit's heading by the same limits, so none of them disagrees with the NMPC's
    tracker."""
    return ConsistencyLimits(ROW_MAX_CURVATURE, math.radians(tracker.consistency_heading_deg),
                             tracker.outlier_distance, tracker.full_evidence_length,
                             tracker.consistency_hold_distance)


class LaneTracker:
    """Smoothed lane lines in the current rover frame."""

    def __init__(self, config: LaneTrackerConfig | None = None) -> None:
        self.config = config or LaneTrackerConfig()
        self.config.validate()
        self.reset()

    def reset(self) -> None:
        self.estimate: Lane | None = None
        # The last estimate after it timed out, still moved with the rover: it is no lane to
        # follow, but the row has not turned while unseen, so it judges the next fit.
        self.reference: Lane | None = None
        self._reference_turn = 0.0  # [rad] turned since the reference was the estimate
        self.lost = False  # short fits refused past the hold: no lane until a long fit
        self._outliers = 0
        self._age = 0.0
        self.gate = RowConsistencyGate(tracker_consistency(self.config))

    def predict(self, motion: Pose, elapsed: float) -> None:
        """The rover moved by `motion` (in the old frame) over `elapsed` seconds.

        With no fit for `timeout` the estimate is dropped, but not its row: at a ragged row
        end the statuses flicker to no_row for a second, and the first fit after it (two
        plants of the next row seen through a gap, at 60 degrees) would otherwise restart
        the track on any direction. The dropped estimate stays as the reference the row
        consistency gate judges that fit against, as it judges every short fit.
        """
        tracked = self.estimate if self.estimate is not None else self.reference
        if tracked is None:
            return
        self._age += elapsed
        tracked = lane_in_frame(tracked, motion)
        self.gate.moved(math.hypot(motion[0], motion[1]))
        if self.estimate is not None and self._age <= self.config.timeout:
            self.estimate = tracked
            return
        self._reference_turn = 0.0 if self.estimate is not None else (
            self._reference_turn + abs(motion[2]))
        self.estimate = None
        # A rover that turned a quarter turn since (a headland turn into the next lane)
        # faces another row: the reference says nothing of it.
        self.reference = tracked if self._reference_turn <= REFERENCE_MAX_TURN else None

    def update(self, measured: Lane, seen_length: float | None = None) -> Lane | None:
        """Blend a new fit (already in the current frame) and return the estimate, or None
        while the lane is lost (see core.row_consistency).

        seen_length: the stretch of row the fit rests on [m]; None means a full view.
        """
        if not measured.is_finite():
            return self.estimate
        if self.estimate is None:
            if self.reference is not None:
                verdict = self.gate.judge(self.reference, measured, seen_length)
                if verdict is not Verdict.ACCEPTED:
                    self.lost = self.lost or verdict is Verdict.LOST
                    return None
            return self._restart(measured)
        verdict = self.gate.judge(self.estimate, measured, seen_length)
        if verdict is Verdict.ACCEPTED and self.lost:
            # Lost, a fit the gate accepts (on enough row, or in line with the track again)
            # restarts the track.
            return self._restart(measured)
        if verdict is not Verdict.ACCEPTED or self.lost:
            self.lost = self.lost or verdict is Verdict.LOST
            self._age = 0.0
            return None if self.lost else self.estimate
        fraction = 1.0 if seen_length is None else min(
            max(seen_length / self.config.full_evidence_length, 0.0), 1.0)
        distance = max(abs(measured.left.intercept - self.estimate.left.intercept),
                       abs(measured.right.intercept - self.estimate.right.intercept))
        if distance > self.config.outlier_distance:
            # Only fits on enough row may overturn the track: at a row end the fits on the
            # last plant swing by a metre from frame to frame, while the track, moved by
            # dead reckoning, still points along the row.
            if fraction >= self.config.restart_evidence_fraction:
                self._outliers += 1
                if self._outliers >= self.config.outlier_limit:
                    return self._restart(measured)
            self._age = 0.0
            return self.estimate
        self._outliers, self._age = 0, 0.0
        gain = self.config.gain * max(fraction**3, 0.01)
        self.estimate = Lane(_blend(self.estimate.left, measured.left, gain),
                             _blend(self.estimate.right, measured.right, gain))
        return self.estimate

    def _restart(self, measured: Lane) -> Lane:
        """The track starts again from this fit."""
        self.estimate, self.reference, self.lost = measured, None, False
        self._outliers, self._age = 0, 0.0
        return measured


def _blend(previous: Line, measured: Line, gain: float) -> Line:
    angle = (1 - gain) * math.atan(previous.slope) + gain * math.atan(measured.slope)
    return Line(math.tan(angle), (1 - gain) * previous.intercept + gain * measured.intercept)
