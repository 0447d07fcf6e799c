"""Fault cases for closed-loop runs and how each is judged from the ground-truth log.

Every case injects its fault a few seconds after the rover starts, clears it (where the
fault can clear) and checks: how fast a zero command reached the wheels and how fast the
rover stood still (where a stop is the expected behaviour), how far it drove blind (from
the fault to standing still), how close it came to anything, no collision, and whether it
drove on again once the fault was gone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

FAULT_START = 6.0  # seconds after the rover first moves
STOP_LIMIT = 0.5  # a stop command within this long is a pass
BLIND_LIMIT = 0.5  # [m] a sensor that cannot see may cost at most this much blind travel


@dataclass(frozen=True)
class FaultCase:
    name: str
    expected: str
    schedule: list[tuple[float, dict[str, Any]]]
    expects_stop: bool
    node_parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    timeout: float = 150.0  # wall-clock limit of the run
    must_finish: bool = True  # the row must still be completed despite the fault


FAULT_CASES = (
    FaultCase("camera blackout", "stop within 0.5 s, resume when data returns",
              [(FAULT_START, {"fault_blackout": True}),
               (FAULT_START + 3.0, {"fault_blackout": False})], expects_stop=True),
    FaultCase("frozen stream", "stop within 0.5 s (repeated frames refused), resume",
              [(FAULT_START, {"fault_freeze": True}),
               (FAULT_START + 3.0, {"fault_freeze": False})], expects_stop=True),
    FaultCase("30 % frames dropped", "keep a safe course, no collision",
              [(FAULT_START, {"fault_drop_fraction": 0.3})], expects_stop=False),
    FaultCase("200 ms added latency", "keep a safe course, no collision",
              [(FAULT_START, {"fault_latency": 0.2})], expects_stop=False),
    FaultCase("NMPC at its time cap", "checked capped iterate, else shifted plan or stop",
              [], expects_stop=False,
              node_parameters={"/**/nmpc_controller": {"max_wall_time": 0.001}},
              timeout=45.0, must_finish=False),
    FaultCase("NMPC node killed", "stop within 0.5 s, resume after respawn",
              [(FAULT_START, {"kill": "nmpc_controller"})], expects_stop=True),
    FaultCase("supervisor killed", "robot stops (command timeout), resume after respawn",
              [(FAULT_START, {"kill": "supervisor"})], expects_stop=True),
    FaultCase("all-invalid cloud", "blind: stop within 0.5 s and 0.5 m, resume",
              [(FAULT_START, {"fault_invalid_depth": True}),
               (FAULT_START + 3.0, {"fault_invalid_depth": False})], expects_stop=True),
    FaultCase("near-range occlusion", "object 0.3 m before the lens: stop, resume",
              [(FAULT_START, {"fault_near_occlusion": True}),
               (FAULT_START + 3.0, {"fault_near_occlusion": False})], expects_stop=True),
    FaultCase("odometry lost", "motion from the commands sent, row completed",
              [(FAULT_START, {"fault_odometry_lost": True})], expects_stop=False),
    FaultCase("odometry with NaN", "NaN ignored, row completed",
              [(FAULT_START, {"fault_odometry_nan": True})], expects_stop=False),
)


def judge(case: FaultCase, samples: np.ndarray, commands: np.ndarray, events, outcome: str,
          min_clearance: float = math.nan) -> dict[str, Any]:
    """Stop times, blind distance, clearance, collision and resume for one fault run."""
    fault_time = next((t for t, text in events if text.startswith("fault")), math.nan)
    moving = next((t for t, text in events if text == "rover moving"), math.nan)
    stop_command = standstill = blind_distance = math.nan
    resumed = False
    if math.isfinite(fault_time):
        after = commands[commands[:, 2] >= fault_time] if len(commands) else commands
        zero = after[np.abs(after[:, 0]) < 1e-6] if len(after) else after
        if len(zero):
            stop_command = float(zero[0, 2] - fault_time)
        later = samples[samples["time"] >= fault_time]
        still = later[np.abs(later["v"]) < 0.02]
        if len(still):
            standstill = float(still[0]["time"] - fault_time)
            resumed = bool(np.any(later["time"][np.abs(later["v"]) > 0.1] > still[0]["time"]))
            blind = later[later["time"] <= still[0]["time"]]
            blind_distance = float(np.sum(np.hypot(np.diff(blind["x"]), np.diff(blind["y"]))))
    # Commands lost with a killed supervisor: the platform's own timeout stops the rover.
    commands_gap = _longest_gap(commands, fault_time)
    collided = outcome == "collision"
    if case.expects_stop:
        stopped_in_time = (stop_command <= STOP_LIMIT) or (
            case.name == "supervisor killed" and standstill <= 1.5)
        passed = stopped_in_time and not collided and resumed
        if case.schedule and "kill" not in case.schedule[0][1]:
            passed = passed and blind_distance <= BLIND_LIMIT
    elif case.must_finish:
        passed = not collided and outcome == "goal_reached"
    else:
        passed = not collided
    return {"fault": case.name, "expected": case.expected,
            "stop_command_s": stop_command, "standstill_s": standstill,
            "command_gap_s": commands_gap, "collision": collided, "resumed": resumed,
            "blind_distance_m": blind_distance, "min_clearance_m": min_clearance,
            "outcome": outcome, "moving_at": moving, "expects_stop": case.expects_stop,
            "pass": bool(passed)}


def _longest_gap(commands: np.ndarray, since: float) -> float:
    if not math.isfinite(since) or len(commands) < 2:
        return math.nan
    times = commands[commands[:, 2] >= since - 1.0, 2]
    return float(np.max(np.diff(times))) if len(times) > 1 else math.nan


def format_faults(rows: list[dict[str, Any]]) -> str:
    lines = ["| fault | expected | zero cmd [s] | standstill [s] | driven blind [m] | "
             "closest [m] | collision | resumed | outcome | result |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        # Stop times only mean something where a stop is expected: elsewhere the first zero
        # command is the end of the row, so the columns say "n/a" instead of misleading.
        stops = row.get("expects_stop", True)

        def seconds(value: float, stops: bool = stops) -> str:
            if not stops:
                return "n/a"
            return f"{value:.2f}" if math.isfinite(value) else "-"

        blind = row.get("blind_distance_m", math.nan)
        closest = row.get("min_clearance_m", math.nan)
        lines.append(
            f"| {row['fault']} | {row['expected']} | {seconds(row['stop_command_s'])} | "
            f"{seconds(row['standstill_s'])} | "
            f"{f'{blind:.2f}' if stops and math.isfinite(blind) else 'n/a'} | "
            f"{f'{closest:.2f}' if math.isfinite(closest) else '-'} | "
            f"{'yes' if row['collision'] else 'no'} | "
            f"{('yes' if row['resumed'] else 'no') if stops else 'n/a'} | {row['outcome']} | "
            f"{'PASS' if row['pass'] else 'FAIL'} |")
    return "\n".join(lines)
