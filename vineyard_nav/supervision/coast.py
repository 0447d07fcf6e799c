"""The blind coast out of a row (or through a gap): along the tracked row, never across it.

Once the view is lost after real travel the supervisor drives on straight without a fit.
Straight ahead is only right when the rover faces along the row: at a ragged row end the
NMPC can have turned it toward a gap in a row on the last short fits, and a straight coast
from there drives into the canopy beyond the gap. The row's direction is still known: the
last trusted fit's, dead-reckoned by the rover's turn since. The rover may be off it by as
much as a new fit may turn from it (core.row_consistency: a fit's wobble plus the row's
largest bend over the metres since that fit and the stretch it rested on); further off, the
rover cannot be facing along the row, and it pivots on the spot back onto that direction
first (through the collision guard, like every command), then coasts. Past the tracker's
hold distance the dead-reckoned direction is no longer trusted either (the lane is lost): a
rover off it stops instead of pivoting onto a guess.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from vineyard_nav.core.pose import clamp
from vineyard_nav.core.row_consistency import ConsistencyLimits, heading_limit

# [1/s] turn rate per radian of heading error while re-aligning: the fallback controller's
# default gain (core.fallback), the same law that realigns a lost rover.
COAST_HEADING_GAIN = 1.0


class CoastState(StrEnum):
    COASTING = "coasting"  # along the tracked row (or straight: nothing tracked)
    REALIGNING = "realigning"  # on the spot back onto the tracked row
    STOPPED = "stopped"  # off the tracked row, which is too old to pivot onto


@dataclass(frozen=True, slots=True)
class CoastCommand:
    state: CoastState
    linear: float
    angular: float
    heading_error: float  # [rad] the tracked row's direction in the rover frame (0: unknown)


def coast_heading_limit(limits: ConsistencyLimits, since_fit: float, evidence: float) -> float:
    """How far [rad] the rover's heading may be off the tracked row when a coast starts or
    goes on: as far as a new fit may turn from the trusted one, `since_fit` metres back and
    resting on `evidence` metres of row (up to the gate's short_evidence, from which the
    gate takes a fit whatever its turn)."""
    return heading_limit(limits, since_fit, min(evidence, limits.short_evidence))


def aligned_band(limits: ConsistencyLimits) -> float:
    """A re-alignment ends within half a fit's wobble [rad]: closer is what one fit cannot
    tell apart, and the band sits well inside coast_heading_limit (hysteresis)."""
    return 0.5 * limits.heading_wobble


def pivotable(tracked: float | None, since_fit: float, limits: ConsistencyLimits) -> bool:
    """Whether the tracked row's direction may be pivoted onto: there is one, and it rests
    on no more than the tracker's hold distance of dead reckoning since its fit."""
    return tracked is not None and math.isfinite(tracked) and (
        since_fit <= limits.hold_distance)


def coast_command(tracked: float | None, since_fit: float, evidence: float, realigning: bool,
                  limits: ConsistencyLimits, speed: float,
                  angular_max: float) -> CoastCommand:
    """One tick of the coast: `tracked` the row's direction in the rover frame [rad,
    positive left] (None: no trusted fit to check against, the coast goes straight),
    `since_fit` the metres driven since that fit, `evidence` the metres of row it rested
    on, `realigning` whether the last tick was pivoting. Within the limit the coast goes
    straight, as the rover faced when the view was lost."""
    if tracked is None or not math.isfinite(tracked):
        return CoastCommand(CoastState.COASTING, speed, 0.0, 0.0)
    off = abs(tracked)
    limit = (aligned_band(limits) if realigning
             else coast_heading_limit(limits, since_fit, evidence))
    if off <= limit:
        return CoastCommand(CoastState.COASTING, speed, 0.0, tracked)
    if not pivotable(tracked, since_fit, limits):
        return CoastCommand(CoastState.STOPPED, 0.0, 0.0, tracked)
    angular = clamp(COAST_HEADING_GAIN * tracked, -angular_max, angular_max)
    return CoastCommand(CoastState.REALIGNING, 0.0, angular, tracked)


def coast_reason(command: CoastCommand, started_off: float, since_fit: float,
                 status: str) -> str:
    """The decision's reason; a re-alignment names the error it started from, so the node
    logs it once rather than every tick."""
    if command.state is CoastState.REALIGNING:
        return (f"row end: heading {math.degrees(started_off):.0f} deg off the tracked row, "
                "re-aligning")
    if command.state is CoastState.STOPPED:
        return (f"row end: heading {math.degrees(started_off):.0f} deg off the tracked row, "
                f"its last trusted fit {since_fit:.1f} m back: stopping")
    return f"row {status}: coasting straight"
