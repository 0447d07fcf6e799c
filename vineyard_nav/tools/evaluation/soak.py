"""`vineyard-nav eval faults --soak MINUTES`: one long row at camera rate, sampled over time.

Reports, per interval, the resident memory of every node process, the command rate the
robot saw and the supervisor's cloud-to-command latency, so a leak or a slow decay shows
as a trend rather than hiding in a single average.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import psutil

from vineyard_nav.tools.evaluation.closed_loop import (
    ClosedLoopOptions,
    resolve_scenario,
    run_closed_loop,
)


def soak_scenario(minutes: float, speed: float = 0.4):
    """The default straight row, long enough to drive for the whole soak."""
    base = resolve_scenario("straight_1p5", 0)
    length = speed * 60.0 * minutes + 5.0
    return replace(base, name=f"soak_{minutes:g}min", row=replace(base.row, length=length))


def run_soak(minutes: float, output: Path, interval: float = 10.0) -> list[dict[str, Any]]:
    samples: list[dict[str, Any]] = []
    state = {"next": interval, "commands": 0, "time": 0.0}

    def on_tick(elapsed, graph, simulator, monitor) -> None:
        if elapsed < state["next"]:
            return
        state["next"] += interval
        memory = {}
        for node in graph.managed:
            try:
                memory[node.name] = psutil.Process(node.process.pid).memory_info().rss / 2**20
            except (psutil.Error, AttributeError):
                memory[node.name] = math.nan
        memory["simulator"] = psutil.Process().memory_info().rss / 2**20
        commands = simulator.commands_received
        rate = (commands - state["commands"]) / max(elapsed - state["time"], 1e-6)
        state["commands"], state["time"] = commands, elapsed
        supervisor = monitor.diagnostics.get("supervisor", {})
        samples.append({"time_s": round(elapsed, 1), "command_rate_hz": rate,
                        "latency_p95_ms": float(supervisor.get("latency_p95_ms", "nan")),
                        **{f"rss_{name}_mb": value for name, value in memory.items()}})

    run_closed_loop(ClosedLoopOptions(scenario=soak_scenario(minutes), seed=0,
                                      timeout=minutes * 60.0 + 90.0, output=output,
                                      on_tick=on_tick))
    return samples


def format_soak(samples: list[dict[str, Any]]) -> str:
    if not samples:
        return "no samples (the run ended before the first interval)"
    keys = [k for k in samples[0] if k.startswith("rss_")]
    lines = ["| t [s] | cmd [Hz] | lat p95 [ms] | " + " | ".join(
        k[4:-3] + " [MB]" for k in keys) + " |", "|---" * (3 + len(keys)) + "|"]
    for sample in samples:
        lines.append(f"| {sample['time_s']:.0f} | {sample['command_rate_hz']:.1f} | "
                     f"{sample['latency_p95_ms']:.0f} | "
                     + " | ".join(f"{sample[k]:.0f}" for k in keys) + " |")
    first, last = samples[0], samples[-1]
    growth = ", ".join(f"{k[4:-3]} {last[k] - first[k]:+.0f} MB" for k in keys)
    lines.append(f"memory growth first to last sample: {growth}")
    return "\n".join(lines)
