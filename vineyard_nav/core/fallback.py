"""The paper's fallback controller: turn back into line with the row, then hand over.

Used when the row fitter reports a near-perpendicular line or loses the row. With no
localisation, the row direction is only known from the last trusted fit; after that the
heading error is kept up to date by integrating the commanded angular velocity (dead
reckoning on commands, which is all a camera-only rover has while the row is out of view).

A new fit replaces that direction only if the row could have turned that way since the last
trusted one (core.row_consistency, the lane tracker's rule): at a ragged row end a fit on a
couple of metres of plants can be a line through a gap to the next row, 60 degrees off, and
realigning to it turns the rover into the row. A fit on enough row always counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vineyard_nav.core.geometry import Line
from vineyard_nav.core.pose import clamp, wrap_angle
from vineyard_nav.core.row_consistency import (
    DEFAULT_LIMITS,
    ConsistencyLimits,
    heading_consistent,
)
from vineyard_nav.core.settings import check_settings, setting


@dataclass(frozen=True, slots=True)
class FallbackConfig:
    """Gains and tolerances of the realignment P-controller (radians, m/s, rad/s)."""

    gain: float = setting(
        1.0, "Turn rate per radian of heading error [1/s]: higher realigns faster, up to the "
        "angular velocity limit.", minimum=0.05, maximum=10.0)
    angular_velocity_max: float = setting(
        0.5, "Largest turn rate of the realignment [rad/s] (the robot's omega_max).",
        minimum=0.01, maximum=4.0)
    creep_velocity: float = setting(
        0.0, "Forward speed while the heading error is within creep_error_max [m/s], small "
        "enough that creeping cannot push the rover into a row; 0 realigns on the spot.",
        minimum=0.0, maximum=0.5)
    creep_error_max: float = setting(
        math.radians(10.0), "Heading error [rad] within which the rover may creep forward.",
        minimum=0.0, maximum=1.57)
    aligned_tolerance: float = setting(
        math.radians(3.0), "Aligned once the error stays within this [rad] for hold_steps "
        "steps: the NMPC takes over again.", minimum=0.001, maximum=0.5)
    release_tolerance: float = setting(
        math.radians(6.0), "The aligned flag drops only when the error leaves this [rad], "
        "at least aligned_tolerance: hysteresis against chatter.",
        minimum=0.001, maximum=1.0)
    hold_steps: int = setting(
        3, "Steps the error must stay within aligned_tolerance before the rover counts as "
        "aligned.", minimum=1, maximum=100)

    def validate(self) -> None:
        """Raise ValueError on settings that would make the law unstable or never release."""
        check_settings(self)
        if self.release_tolerance < self.aligned_tolerance:
            raise ValueError("release_tolerance must be >= aligned_tolerance")


@dataclass(frozen=True, slots=True)
class FallbackCommand:
    """One step of the fallback: the command and whether the NMPC may take over again."""

    linear: float
    angular: float
    heading_error: float
    aligned: bool
    # False until a trusted row direction has been given: the command is then a stop.
    has_direction: bool = True

    @property
    def command(self) -> tuple[float, float]:
        return self.linear, self.angular


class FallbackController:
    """Saturated proportional realignment on the heading error to the last trusted row."""

    def __init__(self, config: FallbackConfig | None = None,
                 limits: ConsistencyLimits = DEFAULT_LIMITS) -> None:
        self.config = config or FallbackConfig()
        self.config.validate()
        self.limits = limits
        self.refused = 0  # fits refused as inconsistent since the last reset, for diagnostics
        self.reset()

    def reset(self) -> None:
        """Forget the row direction (nothing trusted yet) and the last command."""
        self._heading_error: float | None = None
        # Whether the direction came from a trusted fit (else a near-perpendicular guess,
        # which the next fit replaces unchecked), and the metres driven since it.
        self._trusted = False
        self._travelled = 0.0
        self._last_angular = 0.0
        self._aligned = False
        self._steps_within = 0
        self.refused = 0

    @property
    def heading_error(self) -> float | None:
        """Row direction minus rover heading, in the rover frame (positive: turn left)."""
        return self._heading_error

    @property
    def aligned(self) -> bool:
        return self._aligned

    @property
    def travelled(self) -> float:
        """Metres driven since the direction was last set [m]."""
        return self._travelled

    def set_heading_error(self, heading_error: float, trusted: bool = True) -> None:
        """A row direction in the current rover frame (radians, positive left); `trusted`
        False for a guess the next fit may replace unchecked."""
        if math.isfinite(heading_error):
            self._heading_error = wrap_angle(heading_error)
            self._trusted = trusted
            self._travelled = 0.0

    def set_row_line(self, line: Line, seen_length: float | None = None) -> bool:
        """Trust a fitted row line (or the middle line) resting on `seen_length` metres of
        row (None: a fit on enough row); returns whether it was accepted.

        The fitter's lines are within (-90, 90) deg of the rover's x axis, so this assumes
        the rover still faces the row's direction of travel, true while the fit is trusted.
        A short fit the row could not have turned to since the last trusted direction
        (its bend over the metres driven and seen, plus a fit's wobble) is refused, and the
        dead-reckoned direction stands.
        """
        if not line.is_finite():
            return False
        if (self._trusted and self._heading_error is not None and seen_length is not None
                and not heading_consistent(self.limits, self._heading_error, line.angle,
                                           self._travelled, seen_length)):
            self.refused += 1
            return False
        self.set_heading_error(line.angle)
        return True

    def seed_row_line(self, line: Line) -> None:
        """A first direction from a near-perpendicular fit, when nothing is trusted yet (a
        rover started across the row): a guess, so the first trusted fit replaces it
        whatever its angle."""
        if self._heading_error is None and line.is_finite():
            self.set_heading_error(line.angle, trusted=False)

    def advance(self, angular_velocity: float, duration: float, linear_velocity: float = 0.0
                ) -> None:
        """Account for moving at (linear_velocity, angular_velocity) for duration seconds
        (any controller's command).

        Turning left by omega * dt rotates the row right by the same angle in the rover
        frame; no odometry is needed, only the commands actually sent. The distance driven
        widens how far the row may have bent before the next fit.
        """
        if self._heading_error is None:
            return
        if not (math.isfinite(duration) and duration > 0.0):
            return
        if math.isfinite(angular_velocity):
            self._heading_error = wrap_angle(self._heading_error - angular_velocity * duration)
        if math.isfinite(linear_velocity):
            self._travelled += abs(linear_velocity) * duration

    def step(self, elapsed: float = 0.0) -> FallbackCommand:
        """Integrate our own last command over `elapsed`, then command the next turn."""
        self.advance(self._last_angular, elapsed)
        if self._heading_error is None:
            self._last_angular = 0.0
            return FallbackCommand(0.0, 0.0, 0.0, aligned=False, has_direction=False)
        config = self.config
        error = self._heading_error
        limit = config.angular_velocity_max
        angular = clamp(config.gain * error, -limit, limit)
        linear = config.creep_velocity if abs(error) <= config.creep_error_max else 0.0
        self._update_aligned(abs(error))
        self._last_angular = angular
        return FallbackCommand(linear, angular, error, aligned=self._aligned)

    def _update_aligned(self, magnitude: float) -> None:
        config = self.config
        if self._aligned:
            if magnitude > config.release_tolerance:
                self._aligned = False
                self._steps_within = 0
            return
        self._steps_within = self._steps_within + 1 if magnitude <= config.aligned_tolerance else 0
        self._aligned = self._steps_within >= config.hold_steps
