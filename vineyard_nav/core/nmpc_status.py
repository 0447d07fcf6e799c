"""What the NMPC's answer means to the supervisor, in a few words it can act on.

The supervisor chooses a command source from the row detector's status, but the row
detector cannot tell the NMPC's own stop apart from following the row: at a ragged row end
the detector still reports a lane (short fits of the next row seen through the gaps) while
the NMPC's lane tracker has lost the lane. The NMPC node publishes this state on
nmpc/status (a std_msgs/String carrying the value, so no custom interface is needed) and
the lock-step loop hands it over directly; the supervisor turns a lane lost after real
travel into the row end and holds in front of no passage.

The NMPC's status strings are classified by their prefix, the contract with the NMPC core:
"lane lost" is the lane tracker's lost state (core.row_following). "no passage" (an obstacle
across the lane the plan does not fit past) is part of the contract the supervisor holds on,
but the NMPC core does not send it: it has no passage test.
"""

from __future__ import annotations

from enum import StrEnum

from vineyard_nav.core.nmpc_config import FallbackKind, NmpcResult

LANE_LOST_PREFIX = "lane lost"
NO_PASSAGE_PREFIX = "no passage"


class NmpcState(StrEnum):
    TRACKING = "tracking"  # a plan along the lane (the solver's own or its capped iterate)
    NO_LANE = "no_lane"  # no lane in the frame (or none recent): the node sends a zero
    LANE_LOST = "lane_lost"  # the fits disagree with the tracked row for too long: a stop
    NO_PASSAGE = "no_passage"  # an obstacle across the lane it does not fit past: a stop
    SOLVER_FALLBACK = "solver_fallback"  # the solver failed: the shifted plan or a stop


def nmpc_state(status: str, fallback: FallbackKind) -> NmpcState:
    """The state of one answer from its status string and the fallback it used. The
    prefixes win over the fallback: a lane lost or no passage is a stop by design, not a
    solver failure."""
    text = status.strip().lower()
    if text.startswith(LANE_LOST_PREFIX):
        return NmpcState.LANE_LOST
    if text.startswith(NO_PASSAGE_PREFIX):
        return NmpcState.NO_PASSAGE
    if fallback in (FallbackKind.SHIFTED_PLAN, FallbackKind.STOP):
        return NmpcState.SOLVER_FALLBACK
    return NmpcState.TRACKING


def result_state(result: NmpcResult | None) -> NmpcState:
    """The state of a step's answer; None (the frame had no lane) is NO_LANE."""
    if result is None:
        return NmpcState.NO_LANE
    return nmpc_state(result.status, result.fallback)


def parse_nmpc_state(text: str) -> NmpcState | None:
    """The state named on nmpc/status, or None for a value this version does not know
    (treated as unknown: no motion is started from it)."""
    try:
        return NmpcState(text.strip())
    except ValueError:
        return None
