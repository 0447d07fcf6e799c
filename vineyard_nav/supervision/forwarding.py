"""The one voice that reaches the wheels: the chosen command, clamped, through the guard.

The supervisor node and the simulated-time evaluation loop both forward commands through
this class, so what is measured offline is what drives the rover: the active controller's
command (or zero), clamped to the configured limits (never NaN), limited by the collision
guard (which works from the raw sensor data, independently of the row fit), recorded in the
odometer, and counted into the distance travelled. It also tells when the rover is blocked:
standing still in front of an obstacle for a while, which the supervisor reports and waits
out.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from vineyard_nav.core.collision_guard import CollisionGuard, GuardDecision, GuardState
from vineyard_nav.core.nmpc_config import VelocityLimits
from vineyard_nav.core.obstacle_hold import MOVING, ObstacleHold
from vineyard_nav.core.odometry import Odometer

# A forwarding gap longer than this [s] is not counted as travel (the node was not sending).
MAX_TRAVEL_INTERVAL = 0.2


@dataclass(frozen=True, slots=True)
class Forwarded:
    """What was sent, what the guard made of it, and whether the rover is blocked."""

    linear: float
    angular: float
    guard: GuardDecision
    blocked: bool


class CommandForwarder:
    """Clamp, guard, record, count: everything between a decision and cmd_vel."""

    def __init__(self, limits: VelocityLimits, guard: CollisionGuard | None,
                 odometer: Odometer | None = None, blocked_after: float = 1.0,
                 blocked_distance: float = 1.0, resume_delay: float = 1.0) -> None:
        self.limits = limits
        self.guard = guard
        # After an obstacle stop the rover waits for the way rather than steering around
        # what stopped it (core.obstacle_hold); it may drive off once the stop zone at its
        # top speed is free straight ahead.
        self.hold = None if guard is None else ObstacleHold(
            guard.config.stop_zone(limits.linear_max),
            resume_delay)
        self.odometer = odometer or Odometer()
        self.blocked_after = blocked_after
        self.blocked_distance = blocked_distance
        self.travelled = 0.0
        self.last_time: float | None = None
        self.last_decision: GuardDecision | None = None
        self._stopped_since: float | None = None
        self.blocked = False

    def restart(self) -> None:
        """A new mission: the distance travelled starts again from zero."""
        self.travelled = 0.0
        self.last_time = None
        self._stopped_since = None
        self.blocked = False
        if self.hold is not None:
            self.hold.reset()

    def forward(self, linear: float, angular: float, now: float,
                driving: bool = True) -> Forwarded:
        """The command to send at `now` for the active controller's (linear, angular);
        driving is False when no controller is in charge (a hold: the command is zero, and
        standing still then is not being blocked)."""
        linear, angular = self.limits.clip(linear, angular) if driving else (0.0, 0.0)
        decision = self._guarded(linear, angular, now)
        if self.hold is not None and driving and self.hold.update(linear, decision, now):
            decision = replace(decision, linear=0.0, angular=0.0, state=GuardState.STOPPED,
                               reason=decision.reason if decision.state is GuardState.STOPPED
                               else "waiting for the way ahead to clear")
        self._count_travel(now)
        self.odometer.add_command(now, decision.linear, decision.angular)
        self._note_blocked(linear, decision, now, driving)
        self.last_decision = decision
        return Forwarded(decision.linear, decision.angular, decision, self.blocked)

    def _guarded(self, linear: float, angular: float, now: float) -> GuardDecision:
        guard = self.guard
        if guard is None:
            return GuardDecision(linear, angular, GuardState.CLEAR)
        motion = None
        if guard.view is not None:
            motion = self.odometer.motion(guard.view.stamp, now)
        return guard.limit(linear, angular, now, motion)

    def _count_travel(self, now: float) -> None:
        if self.last_time is not None and now > self.last_time:
            start = max(self.last_time, now - MAX_TRAVEL_INTERVAL)
            self.travelled += self.odometer.distance(start, now)
        self.last_time = now

    def _note_blocked(self, requested: float, decision: GuardDecision, now: float,
                      driving: bool) -> None:
        """Blocked: a controller in charge, yet standing still for blocked_after seconds,
        because the guard stopped it or because an obstacle stands within blocked_distance
        straight ahead (the planner itself stopped in front of it)."""
        held = driving and abs(decision.linear) < MOVING and (
            (decision.state is GuardState.STOPPED and requested > MOVING)
            or decision.ahead <= self.blocked_distance)
        if not held:
            self._stopped_since = None
            self.blocked = False
            return
        if self._stopped_since is None:
            self._stopped_since = now
        self.blocked = now - self._stopped_since >= self.blocked_after
