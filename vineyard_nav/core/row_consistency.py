"""Row-direction consistency: a short fit the row could not have produced is not the row.

A vineyard row is smooth: its heading turns by at most its curvature times the distance
along it, and the row fitter already refuses bends tighter than max_curvature. The lane
tracker carries its last trusted lane into every new frame by odometry, so that prediction
and a new fit may differ by the row's bend over the distance driven since the trust and over
the stretch the fit rests on, plus the wobble of a single fit. A fit on a short stretch of
row that jumps further than that (the last plants of a ragged row end, a gap's view of the
next row) is a wrong fit, not the row turning: it is refused and the prediction is held,
for a bounded distance of dead reckoning. Past that distance the lane is lost, and the
row follower stops as for any lost row, until a fit on enough row restarts the track.

A fit on a long stretch of row is never refused here: it can correct a wrong track, and the
tracker's own outlier rule decides whether it does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from vineyard_nav.core.geometry import Lane
from vineyard_nav.core.pose import wrap_angle
from vineyard_nav.core.row_fitter_config import RowFitterConfig

# The row fitter refuses bends tighter than this, so no row turns faster between two fits.
ROW_MAX_CURVATURE: float = RowFitterConfig.__dataclass_fields__["max_curvature"].default
HEADING_WOBBLE_DEG = 8.0  # [deg] allowed on top of the bend (LaneTrackerConfig's default)
FULL_EVIDENCE = 3.0  # [m] of row under which a fit is gated (the default)


class Verdict(StrEnum):
    ACCEPTED = "accepted"  # consistent, or on enough row to be judged by the tracker
    HELD = "held"  # refused: the prediction stands in for it
    LOST = "lost"  # refused for longer than the hold: no lane until a long fit


@dataclass(frozen=True, slots=True)
class ConsistencyLimits:
    """What separates a row that turns from a fit that jumps (all measured or physical)."""

    max_curvature: float  # [1/m] the tightest bend a row has (the row fitter's limit)
    heading_wobble: float  # [rad] a single fit's heading jitter on a straight row
    offset_wobble: float  # [m] its lateral jitter at the rover
    short_evidence: float  # [m] fits resting on less row than this are gated
    hold_distance: float  # [m] dead reckoning on the prediction before the lane is lost

    def __post_init__(self) -> None:
        for name in ("max_curvature", "heading_wobble", "offset_wobble", "short_evidence",
                     "hold_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")


def heading_limit(limits: ConsistencyLimits, travelled: float, seen_length: float) -> float:
    """Largest heading change [rad] a row can show between the prediction (trusted
    `travelled` metres back) and a fit resting on `seen_length` metres of it: its bend over
    both stretches, plus a fit's wobble."""
    return limits.heading_wobble + limits.max_curvature * (max(travelled, 0.0)
                                                           + max(seen_length, 0.0))


def offset_limit(limits: ConsistencyLimits, travelled: float, seen_length: float) -> float:
    """Largest lateral jump [m] of the lane centre at the rover: the row's sagitta over the
    same stretch, plus a fit's wobble."""
    reach = max(travelled, 0.0) + max(seen_length, 0.0)
    return limits.offset_wobble + 0.5 * limits.max_curvature * reach * reach


def heading_consistent(limits: ConsistencyLimits, predicted: float, measured: float,
                       travelled: float, seen_length: float) -> bool:
    """Whether a fit's row angle [rad] (rover frame) can follow from the predicted one:
    always on enough row, else within heading_limit."""
    if seen_length >= limits.short_evidence:
        return True
    return abs(wrap_angle(measured - predicted)) <= heading_limit(limits, travelled,
                                                                  seen_length)


DEFAULT_LIMITS = ConsistencyLimits(ROW_MAX_CURVATURE, math.radians(HEADING_WOBBLE_DEG), 0.2,
                                   FULL_EVIDENCE, 2.0)


def lane_jump(predicted: Lane, measured: Lane) -> tuple[float, float]:
    """(heading [rad], offset [m]) of the measured lane's middle line from the predicted
    one's, at the rover."""
    old, new = predicted.middle, measured.middle
    return abs(new.angle - old.angle), abs(new.intercept - old.intercept)


@dataclass
class RowConsistencyGate:
    """Judges each fit against the odometry-propagated last trusted lane."""

    limits: ConsistencyLimits
    travelled: float = 0.0  # [m] driven since the last accepted fit
    refused: int = 0  # fits refused in a row, for diagnostics

    def reset(self) -> None:
        self.travelled, self.refused = 0.0, 0

    def moved(self, distance: float) -> None:
        """The rover drove `distance` metres (the odometry that moved the prediction)."""
        if math.isfinite(distance):
            self.travelled += abs(distance)

    def judge(self, predicted: Lane, measured: Lane, seen_length: float | None) -> Verdict:
        limits = self.limits
        if seen_length is None or seen_length >= limits.short_evidence:
            self.reset()
            return Verdict.ACCEPTED
        _, offset = lane_jump(predicted, measured)
        if (heading_consistent(limits, predicted.middle.angle, measured.middle.angle,
                               self.travelled, seen_length)
                and offset <= offset_limit(limits, self.travelled, seen_length)):
            self.reset()
            return Verdict.ACCEPTED
        self.refused += 1
        return Verdict.HELD if self.travelled <= limits.hold_distance else Verdict.LOST
