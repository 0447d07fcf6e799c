"""What the supervisor knows about the world, kept apart from ROS so the tree is testable.

The node writes inputs here from its subscriptions; the behaviours read them and write one
Decision per tick. Times are seconds on one monotonic clock of the caller's choosing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from vineyard_nav.core.geometry import RowStatus


class Mission(StrEnum):
    TRAVERSE = "traverse"
    TRAVERSE_AND_APPROACH = "traverse_and_approach"


class Source(StrEnum):
    """Which controller's command reaches the wheels; NONE means a zero command."""

    NONE = "none"
    NMPC = "nmpc"
    FALLBACK = "fallback"
    APPROACH = "approach"


@dataclass(frozen=True, slots=True)
class Decision:
    behaviour: str
    source: Source
    reason: str


@dataclass(slots=True)
class Command:
    linear: float
    angular: float
    received: float


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    input_timeout: float = 0.35  # no row estimate for this long [s] -> stop
    command_timeout: float = 0.3  # a controller command older than this is not forwarded [s]
    recovery_confirm_frames: int = 3  # near-perpendicular / lost frames before the fallback
    resume_confirm_frames: int = 3  # good frames (and aligned) before handing back to NMPC
    end_of_row_frames: int = 10  # consecutive empty views that confirm the end of the row
    end_of_row_min_travel: float = 2.0  # metres driven before an empty view can end the row

    def validate(self) -> None:
        for name in ("input_timeout", "command_timeout", "end_of_row_min_travel"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("recovery_confirm_frames", "resume_confirm_frames", "end_of_row_frames"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")


@dataclass(slots=True)
class SupervisorContext:
    config: SupervisorConfig = field(default_factory=SupervisorConfig)
    now: float = 0.0
    started: bool = False
    emergency_stop: bool = False
    mission: Mission = Mission.TRAVERSE
    mission_complete: bool = False
    recovering: bool = False
    row_status: RowStatus | None = None
    row_status_time: float = float("-inf")
    status_streak: int = 0  # consecutive frames with the current row status
    travelled: float = 0.0  # metres of forwarded forward motion since start
    commands: dict[Source, Command] = field(default_factory=dict)
    fallback_aligned: bool = False
    approach_state: str = "idle"
    approach_state_time: float = float("-inf")
    decision: Decision = Decision("idle", Source.NONE, "not started")

    def note_row_status(self, status: RowStatus, now: float) -> None:
        self.status_streak = self.status_streak + 1 if status is self.row_status else 1
        self.row_status = status
        self.row_status_time = now

    def note_command(self, source: Source, linear: float, angular: float, now: float) -> None:
        self.commands[source] = Command(linear, angular, now)

    def fresh_command(self, source: Source) -> Command | None:
        command = self.commands.get(source)
        if command is None or self.now - command.received > self.config.command_timeout:
            return None
        return command

    def row_is_stale(self) -> bool:
        return self.now - self.row_status_time > self.config.input_timeout

    def start(self) -> None:
        """An explicit start clears the latched emergency stop and a completed mission."""
        self.started = True
        self.emergency_stop = False
        self.mission_complete = False
        self.recovering = False
        self.travelled = 0.0

    def stop(self) -> None:
        self.started = False
