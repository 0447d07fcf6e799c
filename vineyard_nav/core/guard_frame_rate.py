"""Which camera frames the collision guard observes when the camera runs faster than it needs.

The guard's stop and slow-down zones, its reaction time and its safety tests are set for a
view refreshed at GUARD_FRAME_RATE (the 15 Hz the package is tuned and tested at); a D455 at
its default 30 Hz doubles the guard's work (its per-frame cost: `vineyard-nav bench graph`)
for a view 33 ms fresher. While the last decision was clear and nothing stands within the
zones at full speed, every frame closer than the guard's period to the last one observed is
skipped; the moment anything is near (or the view is blind, or missing), every frame is
observed again.
At 1.0 m/s a skipped frame is 3 cm of travel, inside the 0.2 s reaction time the stop zone
already counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vineyard_nav.core.collision_guard import GuardDecision, GuardState
from vineyard_nav.core.collision_guard_config import CollisionGuardConfig

# The view rate the guard's zones and safety tests are measured at [Hz] (lock-step and the
# closed loop run the camera at 15 Hz: test/closed_loop/test_safety_lockstep.py).
GUARD_FRAME_RATE = 15.0
# A frame this share of the guard's period after the last observed one is observed: camera
# jitter must not turn 15 Hz into 7.5 Hz.
PERIOD_TOLERANCE = 0.9


def at_ease(decision: GuardDecision | None, config: CollisionGuardConfig,
            max_linear_speed: float) -> bool:
    """Nothing near: the last decision was clear and its free distance, along the command
    and straight ahead, lies beyond the stop and slow-down zones at full speed."""
    if decision is None or decision.state is not GuardState.CLEAR:
        return False
    zone = config.slowdown_zone(max_linear_speed)
    return (decision.free_distance > zone and decision.ahead > zone
            and not math.isnan(decision.ahead))


@dataclass
class GuardFrameRate:
    """Admits a frame to the guard, or skips it (see the module's docstring)."""

    rate: float = GUARD_FRAME_RATE
    last_stamp: float | None = None
    skipped: int = 0

    def admit(self, stamp: float, nothing_near: bool) -> bool:
        since = math.inf if self.last_stamp is None else stamp - self.last_stamp
        if nothing_near and 0.0 <= since < PERIOD_TOLERANCE / self.rate:
            self.skipped += 1
            return False
        self.last_stamp = stamp
        return True
