"""Waiting for the way ahead to clear, rather than manoeuvring around what stands in it.

The collision guard limits each command to what still stops short of the swept footprint,
but it cannot tell a crate from a worker who has just stepped into the lane. Once the rover
has been stopped in front of something (by the guard, or by the planner itself braking for
it), a planner that then turns and creeps around it passes at centimetres, at the speed the
guard grants for a static obstacle: that is how a rover touches the feet or arms of a person
whose legs were all the height band saw. So once the rover has stopped in front of an obstacle,
every command is held at zero (a turn on the spot too) until the way straight ahead has
stayed free beyond the stop zone at top speed for `resume_delay` seconds; then the
controllers drive again under the guard's zones. A way that never clears is reported as
blocked by the forwarder, as any other stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vineyard_nav.core.collision_guard import GuardDecision, GuardState

MOVING = 0.02  # [m/s] below this the rover counts as standing still


@dataclass
class ObstacleHold:
    """Holds the rover after an obstacle stop (see the module's docstring).

    release_distance: the free length [m] straight ahead of the footprint that ends the hold
    (the stop zone at the rover's top speed: from there it may drive off at any speed).
    resume_delay: how long [s] the way must stay free, so a person still stepping out of the
    lane is not driven at.
    """

    release_distance: float
    resume_delay: float = 1.0
    held: bool = False
    holds: int = 0  # obstacle stops that started a hold, for diagnostics
    _free_since: float | None = None
    _moving: bool = False  # the previous command sent drove forward

    def __post_init__(self) -> None:
        if not (math.isfinite(self.release_distance) and self.release_distance >= 0.0):
            raise ValueError(f"release_distance must be finite and >= 0, got "
                             f"{self.release_distance}")
        if not (math.isfinite(self.resume_delay) and self.resume_delay >= 0.0):
            raise ValueError(f"resume_delay must be finite and >= 0, got {self.resume_delay}")

    def reset(self) -> None:
        self.held = False
        self._free_since = None
        self._moving = False

    def update(self, requested_linear: float, decision: GuardDecision, now: float) -> bool:
        """True while the command must be held at zero. A hold starts when the guard stopped
        a forward `requested_linear` for an obstacle, or when the rover comes to a stop (the
        command sent falls to zero from driving forward) with an obstacle within
        release_distance straight ahead; it lasts until the way has been free long enough.
        A rover that stands facing something it never drove at (a start across the row, a
        pivot in the headland) is not held: it may turn away."""
        seeing = decision.state in (GuardState.CLEAR, GuardState.SLOWING, GuardState.STOPPED)
        stopped_for_it = decision.state is GuardState.STOPPED and requested_linear > MOVING
        standing_before_it = (seeing and self._moving and abs(decision.linear) < MOVING
                              and decision.ahead <= self.release_distance)
        self._moving = decision.linear > MOVING
        if stopped_for_it or standing_before_it:
            if not self.held:
                self.holds += 1
            self.held = True
            self._free_since = None
            return True
        if not self.held:
            return False
        if not (seeing and decision.ahead > self.release_distance):
            self._free_since = None
            return True
        if self._free_since is None:
            self._free_since = now
        if now - self._free_since >= self.resume_delay:
            self.reset()
            return False
        return True
