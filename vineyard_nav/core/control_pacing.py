"""Which joined row frames the NMPC solves when the camera runs faster than its control rate.

A D455 at its default 30 Hz delivers a row frame every 33 ms; solving each one spends a
core's share on plans that differ by 3 cm of travel at 1.0 m/s. The NMPC solves at most
`rate` times a second: a frame is solved on arrival when a solve is due and otherwise
skipped (the next one follows within a camera period). Solving on arrival, never later,
keeps the cloud-to-command latency of every command that of its own frame, and the
command answers the newest frame there is. A frame is due when a token is in a bucket
that fills at `rate` and holds TOKEN_CAPACITY (a token bucket): the long-run rate is exactly `rate`
(30 Hz in, 20 Hz out is two frames of every three), a camera at the control rate loses no
frame to its jitter, and no burst of frames gets more than one solve beyond the rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Tokens the bucket holds: a frame up to half a control period early is still solved, and
# after an idle spell at most one solve comes sooner than a period after the last.
TOKEN_CAPACITY = 1.5
# A frame is solved with this share of a token still missing: camera jitter must not turn
# a 30 Hz camera into 10 Hz solves at a 15 Hz control rate. The missing share is a debt the
# next frames pay, so the long-run rate stays `rate`.
EARLY_SHARE = 0.1


@dataclass
class ControlPacing:
    """Admits a row frame to the NMPC, or skips it (see the module's docstring)."""

    rate: float  # most solves per second [Hz]
    tokens: float = TOKEN_CAPACITY
    last_time: float | None = None
    skipped: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0.0):
            raise ValueError(f"control rate must be a positive number of Hz, got {self.rate}")

    def admit(self, now: float) -> bool:
        """True when the frame arriving at `now` [s] is to be solved."""
        if self.last_time is not None:
            since = now - self.last_time
            if since < 0.0:  # the clock went back (a restarted sim clock): start afresh
                self.tokens = TOKEN_CAPACITY
            else:
                self.tokens = min(self.tokens + since * self.rate, TOKEN_CAPACITY)
        self.last_time = now
        if self.tokens >= 1.0 - EARLY_SHARE:
            self.tokens -= 1.0
            return True
        self.skipped += 1
        return False

    def reset(self) -> None:
        """The next frame is solved (after a stop or stale input, nothing waits on pacing)."""
        self.tokens = TOKEN_CAPACITY
