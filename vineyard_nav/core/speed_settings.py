"""Settings that follow from the top speed: what a faster row needs, derived, not tabled.

The defaults are tuned at the paper's 0.4 m/s, and several already follow the commanded
speed on their own: the NMPC drops obstacle points beyond horizon x v_max plus a margin,
the collision guard's stop and slow-down zones are its braking distance at the commanded
speed, and the delay compensation integrates the commands applied since the frame. What
does not is set here from v_max: the horizon (longer in time at speed, as the turns are
wider, and never shorter in distance), the guard's view (it must reach past its own zones
at full speed), the blind coast out of the row. The lane tracker keeps its per-frame
gain: a gain per metre of travel (twice as much blending per frame at 1.0 m/s) measured
worse in lock-step at 1.0 m/s (MAE 0.009 vs 0.008 m straight, 0.022 vs 0.018 m curved,
omega_std up by a third). The row fitter's range is the
sensor's, whatever the speed.

`speed_settings(v_max)` gives them; `node_parameters` writes them as the nodes'
parameters (config/jackal_fast.yaml holds its values at 1.0 m/s, a test keeps the two
equal), and the lock-step and DDS evaluations apply the same values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

# The paper's speed, at which every default of the package is tuned.
REFERENCE_SPEED = 0.4
# The horizon's look-ahead at the reference speed is 2 s (0.8 m); a faster rover looks
# further in time too (its turns are wider), and no rover less far in distance.
REFERENCE_HORIZON_TIME = 2.0
REFERENCE_TIME_STEP = 0.1
LONGEST_HORIZON = 40  # stages: beyond this a solve no longer fits the 0.1 s period here
# The blind coast out of a row's end keeps the reference's share of v_max (0.3 of 0.4):
# the collision guard still watches the camera, and its stop zone grows with the speed.
EXIT_SPEED_SHARE = 0.75
# The guard's view must reach past the stop and slow-down zones at full speed.
GUARD_RANGE_MARGIN = 1.0
GUARD_RANGE_MINIMUM = 4.0
# The row fitter's region of interest ends where the D455's depth noise (0.002 z^2) exceeds
# the border tolerance: more speed cannot buy more range than the sensor has.
PERCEPTION_RANGE = 6.0


@dataclass(frozen=True, slots=True)
class SpeedSettings:
    """What one top speed implies for the planner, the supervisor and the guard."""

    max_linear_speed: float
    horizon: int  # NMPC stages of time_step
    time_step: float
    exit_speed: float  # [m/s] of the supervisor's blind coast out of the row
    guard_front_range: float  # [m]
    guard_slowdown_zone: float  # [m] stop zone + slow-down zone at v_max, for the record
    perception_range: float  # [m], the row fitter's x_max

    @property
    def horizon_time(self) -> float:
        return self.horizon * self.time_step

    @property
    def look_ahead(self) -> float:
        """Distance [m] the plan covers at full speed."""
        return self.horizon_time * self.max_linear_speed


def horizon_stages(speed: float, time_step: float = REFERENCE_TIME_STEP) -> int:
    """Stages that look REFERENCE_HORIZON_TIME ahead at the reference speed, longer above it
    (by the square root of the speed ratio), never less far than the reference's 0.8 m,
    capped at what a solve can afford.

    At omega_max 0.5 rad/s the turning radius is v / omega_max, 2 m at 1.0 m/s: the plan
    must start a sidestep around a box earlier, and the guard's slow-down zone (2.0 m at
    1.0 m/s) must not be reached before the plan has left the box's line. Measured in
    lock-step on obstacle_in_row at 1.0 m/s: 2 s parks the rover 0.09 m from the box
    (stopped by the guard, no way round), 3 s passes it.
    """
    distance = REFERENCE_HORIZON_TIME * REFERENCE_SPEED
    ratio = max(speed / REFERENCE_SPEED, 1.0)
    seconds = max(REFERENCE_HORIZON_TIME * math.sqrt(ratio), distance / max(speed, 1e-3))
    return int(min(max(round(seconds / time_step), 2), LONGEST_HORIZON))


def guard_zone(speed: float, reaction_time: float = 0.2, deceleration: float = 0.8,
               stop_margin: float = 0.05, slowdown_time: float = 1.0,
               slowdown_margin: float = 0.15) -> float:
    """Far end [m] of the collision guard's slow-down zone at `speed` (its own formula)."""
    stopping = speed * reaction_time + speed * speed / (2.0 * deceleration)
    return stopping + stop_margin + slowdown_time * speed + slowdown_margin


def speed_settings(max_linear_speed: float) -> SpeedSettings:
    """Everything speed-dependent at this v_max [m/s]."""
    if not (math.isfinite(max_linear_speed) and max_linear_speed > 0.0):
        raise ValueError("max_linear_speed must be a positive number")
    horizon = horizon_stages(max_linear_speed)
    zone = guard_zone(max_linear_speed)
    return SpeedSettings(
        max_linear_speed=max_linear_speed, horizon=horizon, time_step=REFERENCE_TIME_STEP,
        exit_speed=round(EXIT_SPEED_SHARE * max_linear_speed, 3),
        guard_front_range=round(max(GUARD_RANGE_MINIMUM, zone + GUARD_RANGE_MARGIN), 2),
        guard_slowdown_zone=round(zone, 3), perception_range=PERCEPTION_RANGE)


def node_parameters(settings: SpeedSettings) -> dict[str, dict[str, Any]]:
    """The settings as ROS parameters, keyed like a parameters file (/** and /**/node)."""
    return {
        "/**": {"max_linear_speed": settings.max_linear_speed},
        "/**/nmpc_controller": {
            "horizon": settings.horizon, "time_step": settings.time_step},
        "/**/supervisor": {"guard_front_range": settings.guard_front_range,
                           "exit_speed": settings.exit_speed},
        "/**/row_detector": {"x_max": settings.perception_range},
    }


def lockstep_overrides(settings: SpeedSettings) -> dict[str, Any]:
    """The settings as LockstepOptions fields: the same values the parameters file sets.
    The baseline drives at the same v_max, as its node does over DDS (it reads
    max_linear_speed), so a row at 1.0 m/s compares both controllers at 1.0 m/s."""
    return {"max_linear_speed": settings.max_linear_speed,
            "baseline": {"linear_speed": settings.max_linear_speed},
            "nmpc": {"horizon": settings.horizon, "time_step": settings.time_step},
            "supervisor": {"exit_speed": settings.exit_speed}}
