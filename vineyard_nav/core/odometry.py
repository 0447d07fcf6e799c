"""The rover's own motion: wheel odometry when it is there and sane, else the commands sent.

Dead reckoning carries the row geometry from the frame it was seen in to now, moves the
obstacles remembered in the blind zone, and measures how far the rover has travelled (which
gates the end of the row and the headland turn). Integrating our own commands is right only
while the rover does what it is told: under a twist_mux lock or e-stop, a joystick override
or wheel slip it does not. A Clearpath base publishes its odometry (platform/odom/filtered,
the EKF of wheels and IMU), which measures what the rover really did; the commands remain
the fallback whenever odometry is absent, stalled or broken.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque
from dataclasses import dataclass

from vineyard_nav.core.pose import ORIGIN_POSE, Pose, compose, integrate_pose
from vineyard_nav.core.settings import check_settings, setting


class MotionHistory:
    """Commands with the time they took effect; integrates the motion between two times."""

    def __init__(self, horizon: float = 2.0) -> None:
        self._times: deque[float] = deque()
        self._commands: deque[tuple[float, float]] = deque()
        self._horizon = horizon

    def add(self, time: float, linear: float, angular: float) -> None:
        if not (math.isfinite(time) and math.isfinite(linear) and math.isfinite(angular)):
            return
        if self._times and time < self._times[-1]:
            self.clear()
        self._times.append(time)
        self._commands.append((linear, angular))
        while len(self._times) > 2 and self._times[1] < time - self._horizon:
            self._times.popleft()
            self._commands.popleft()

    def clear(self) -> None:
        self._times.clear()
        self._commands.clear()

    @property
    def earliest(self) -> float | None:
        """Time of the oldest sample kept, or None when empty."""
        return self._times[0] if self._times else None

    def forward_distance(self, start: float, end: float) -> float:
        """Path length driven forward between two times [m]: each sample's forward speed
        until the next sample (or `end`), as in motion()."""
        if end <= start or not self._times:
            return 0.0
        times = list(self._times)
        total = 0.0
        for index, begins in enumerate(times):
            until = times[index + 1] if index + 1 < len(times) else end
            low, high = max(begins, start), min(until, end)
            if high > low:
                total += max(self._commands[index][0], 0.0) * (high - low)
        return total

    def motion(self, start: float, end: float) -> Pose:
        """Pose at `end` in the rover frame at `start` (zero motion before the first command)."""
        pose: Pose = ORIGIN_POSE
        if end <= start or not self._times:
            return pose
        times = list(self._times)
        index = max(bisect_right(times, start) - 1, 0)
        cursor = start
        while cursor < end and index < len(times):
            if times[index] > cursor:
                cursor = min(times[index], end)  # nothing known before the first command
                continue
            until = times[index + 1] if index + 1 < len(times) else end
            until = min(until, end)
            linear, angular = self._commands[index]
            pose = compose(pose, integrate_pose(ORIGIN_POSE, linear, angular, until - cursor))
            cursor = until
            index += 1
        return pose


@dataclass(frozen=True, slots=True)
class OdometryConfig:
    """When odometry is trusted over the commands."""

    timeout: float = setting(
        0.25, "Odometry older than this [s] is stalled: the motion comes from the commands "
        "sent until samples arrive again (a Clearpath base publishes at 50 Hz).",
        minimum=0.02, maximum=5.0)
    max_speed: float = setting(
        5.0, "A reported speed beyond this [m/s] (or an angular one beyond 4x it in rad/s) "
        "is a broken message, ignored like NaN.", minimum=0.1, maximum=50.0)
    history: float = setting(
        3.0, "How far back [s] motion is kept: the oldest camera frame still compensated.",
        minimum=0.5, maximum=60.0)

    def validate(self) -> None:
        check_settings(self)


class Odometer:
    """Two motion histories, odometry and commands, and the rule for which one to believe."""

    def __init__(self, config: OdometryConfig | None = None) -> None:
        self.config = config or OdometryConfig()
        self.config.validate()
        self._odometry = MotionHistory(self.config.history)
        self._commands = MotionHistory(self.config.history)
        self.last_odometry: float | None = None
        self.rejected = 0

    def add_odometry(self, time: float, linear: float, angular: float) -> str | None:
        """Record one odometry twist (body frame) at `time`; the reason it was refused, or
        None when it was taken."""
        config = self.config
        values = (time, linear, angular)
        if not all(math.isfinite(value) for value in values):
            self.rejected += 1
            return "odometry with NaN or infinity"
        if abs(linear) > config.max_speed or abs(angular) > 4.0 * config.max_speed:
            self.rejected += 1
            return f"odometry speed out of range ({linear:.2f} m/s, {angular:.2f} rad/s)"
        if self.last_odometry is not None and time < self.last_odometry:
            self._odometry.clear()  # a restarted driver or a replayed bag: start afresh
        self._odometry.add(time, linear, angular)
        self.last_odometry = time
        return None

    def add_command(self, time: float, linear: float, angular: float) -> None:
        """Record a command the wheels were sent at `time`."""
        self._commands.add(time, linear, angular)

    def odometry_fresh(self, now: float) -> bool:
        return (self.last_odometry is not None
                and 0.0 <= now - self.last_odometry <= self.config.timeout)

    def source(self, start: float, end: float) -> str:
        """'odometry' or 'commands': which history the motion from start to end comes from.

        Odometry must be fresh at `end` and have samples from before `start`: a segment
        that mixes both would add one source's drift to the other's.
        """
        history = self._odometry
        if (self.last_odometry is not None and self.last_odometry >= end - self.config.timeout
                and history.earliest is not None and history.earliest <= start):
            return "odometry"
        return "commands"

    def motion(self, start: float, end: float, command_delay: float = 0.0) -> Pose:
        """Pose at `end` in the rover frame at `start`.

        command_delay: the dead time from a command to the wheels [s]; the motion from the
        commands is that of the ones sent that much earlier (odometry measures the wheels,
        so it needs no shift).
        """
        if self.source(start, end) == "odometry":
            return self._odometry.motion(start, end)
        return self._commands.motion(start - command_delay, end - command_delay)

    def distance(self, start: float, end: float) -> float:
        """Path length driven forward from start to end [m] (reversing does not count)."""
        if self.source(start, end) == "odometry":
            return self._odometry.forward_distance(start, end)
        return self._commands.forward_distance(start, end)

    def clear(self) -> None:
        self._odometry.clear()
        self._commands.clear()
        self.last_odometry = None
