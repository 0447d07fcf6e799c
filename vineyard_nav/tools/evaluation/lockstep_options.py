"""What one lock-step run is asked: the world, the seed, the rates and latencies, overrides.

Apart from the loop (lockstep) and its controller seat (lockstep_pilots), which both read it,
so the seat's stand-ins for the nodes take their settings from one place.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from vineyard_nav.sim.scenario import Scenario


@dataclass
class LockstepOptions:
    scenario: str | Scenario = "straight_1p5"
    seed: int = 0
    camera_rate: float = 15.0
    latency: float = 0.05  # capture to command [s] (the live loop's p95 target)
    # Capture to the supervisor's guard [s]: over DDS a frame reaches the guard this much
    # later (transport and the simulator's render), and the guard limits with the old view.
    guard_latency: float = 0.0
    physics_rate: float = 50.0
    publish_rate: float = 20.0  # the supervisor's repeat rate
    time_limit: float = 150.0  # simulated seconds
    settle_after_goal: float = 6.0
    nmpc: dict[str, Any] = field(default_factory=dict)  # NmpcConfig overrides
    tracker: dict[str, Any] = field(default_factory=dict)  # LaneTrackerConfig overrides
    moving: dict[str, Any] = field(default_factory=dict)  # MovingObstacleConfig overrides
    # Sensor faults as (start, end, SensorFaults fields), in seconds after the rover first
    # moves: e.g. (6.0, 9.0, {"invalid_depth": True}) blanks every depth pixel for 3 s.
    faults: list[tuple[float, float, dict[str, Any]]] = field(default_factory=list)
    odometry: bool = True  # feed the simulator's wheel odometry, as sim.yaml's odom_topic
    baseline: dict[str, Any] = field(default_factory=dict)  # BaselineConfig overrides
    # A rover standing still this long [s] (no speed, no turn, none commanded) has given up
    # or is held for good (a guard blocking on weeds): the run ends there, "stopped".
    stopped_limit: float = 10.0
    max_linear_speed: float = 0.4  # v_max of the NMPC and the supervisor's clamp [m/s]
    supervisor: dict[str, Any] = field(default_factory=dict)  # SupervisorConfig overrides
    output: Any = None  # a directory for the multi-row plot and trace, or None
    # (phase, seconds): an operator's stop the first time the headland turn is in that
    # phase, and the start that many seconds later (the node's start service).
    pause_in_phase: tuple[str, float] | None = None
