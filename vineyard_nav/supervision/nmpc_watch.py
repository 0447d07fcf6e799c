"""The NMPC's own state as the supervisor sees it: the newest one, how long the lane has
been lost, and whether it is recent enough to act on (core.nmpc_status says what each state
means).

A state older than the input timeout, or none at all, is unknown: the tree then behaves as
it does on the row detector's status alone, and no motion is ever started from the NMPC's
state by itself.
"""

from __future__ import annotations

from dataclasses import dataclass

from vineyard_nav.core.nmpc_status import NmpcState


@dataclass(slots=True)
class NmpcWatch:
    state: NmpcState | None = None
    received: float = float("-inf")  # when the newest state arrived [s]
    # Lane-lost answers since the last one that was neither lane lost nor no lane: a frame
    # without a row (the statuses flicker at a row end) keeps the tracker's lost state, so it
    # neither confirms nor clears it.
    lost_streak: int = 0

    def note(self, state: NmpcState | None, now: float) -> None:
        """One answer's state (None: a value this version does not know, i.e. unknown)."""
        if state is NmpcState.LANE_LOST:
            self.lost_streak += 1
        elif state is not NmpcState.NO_LANE:
            self.lost_streak = 0
        self.state = state
        self.received = now

    def current(self, now: float, timeout: float) -> NmpcState | None:
        """The state if it arrived within `timeout` seconds, else None (unknown)."""
        if self.state is None or now - self.received > timeout:
            return None
        return self.state

    def lane_lost(self, now: float, timeout: float, answers: int) -> bool:
        """Whether the lane is lost, current, and confirmed by at least `answers` lane-lost
        answers (one answer on one frame's fit must not end a row)."""
        return (self.current(now, timeout) in (NmpcState.LANE_LOST, NmpcState.NO_LANE)
                and self.lost_streak >= answers)

    def reset(self) -> None:
        self.state, self.received, self.lost_streak = None, float("-inf"), 0
