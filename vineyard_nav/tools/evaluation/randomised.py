"""`vineyard-nav eval --randomised N`: both controllers over N drawn worlds per family.

A hand-made suite is the handful of worlds a controller was tuned on. Here each family of
vineyard (sim.families) draws N worlds, seeds 0..N-1; the NMPC stack and the naive baseline
each drive every one of them, same world and seed, and the table says per family how often
each succeeds, collides, and how accurately and smoothly it drives. A failed world is listed
with its drawn parameters, so it can be driven again on its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from tqdm import tqdm

from vineyard_nav.sim.families import draw_scenario
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.tools.evaluation.comparison import Metrics, compare, tracking_error

CONTROLLER_NAMES = ("nmpc", "baseline")
# One run: (scenario, controller) -> (outcome, metrics).
Runner = Callable[[Scenario, str], tuple[str, Metrics]]


@dataclass
class WorldRun:
    scenario: Scenario
    outcomes: dict[str, str] = field(default_factory=dict)
    metrics: dict[str, Metrics] = field(default_factory=dict)


def shortened(scenario: Scenario, max_length: float | None) -> Scenario:
    """The world with its row cut to max_length [m] (None: as drawn), an S curve's amplitude
    scaled so its curvature is kept; a world the cut would make invalid stays as drawn."""
    row = scenario.row
    if max_length is None or row.length <= max_length:
        return scenario
    factor = max_length / row.length
    try:
        return replace(scenario, row=replace(
            row, length=max_length, s_curve_amplitude=row.s_curve_amplitude * factor**2))
    except ValueError:
        return scenario


def run_randomised(families: Sequence[str], count: int, runner: Runner,
                   max_length: float | None = None) -> dict[str, list[WorldRun]]:
    """Every family's worlds 0..count-1, each driven by both controllers."""
    worlds = [(family, seed) for family in families for seed in range(count)]
    results: dict[str, list[WorldRun]] = {family: [] for family in families}
    with tqdm(total=len(worlds) * len(CONTROLLER_NAMES), desc="randomised", unit="run") as bar:
        for family, seed in worlds:
            run = WorldRun(shortened(draw_scenario(family, seed), max_length))
            for controller in CONTROLLER_NAMES:
                bar.set_postfix_str(f"{family} seed {seed} {controller}")
                outcome, metrics = runner(run.scenario, controller)
                run.outcomes[controller], run.metrics[controller] = outcome, metrics
                bar.update()
                tqdm.write(f"{run.scenario.name} {controller}: {outcome}, MAE "
                           f"{metrics['mae']:.3f} m, omega_std {metrics['omega_std']:.3f}")
            results[family].append(run)
    return results


def _mean(values: list[float]) -> float:
    finite = [value for value in values if math.isfinite(value)]
    return float(np.mean(finite)) if finite else math.nan


def family_summary(runs: list[WorldRun], controller: str) -> dict[str, float]:
    """Success rate, collisions, and the MAE (the paper's and the perpendicular one) and
    omega_std means over the successful runs."""
    metrics = [run.metrics[controller] for run in runs]
    successes = [m for m in metrics if m.get("success")]
    return {"runs": float(len(metrics)),
            "success_rate": len(successes) / len(metrics) if metrics else math.nan,
            "collisions": float(sum(bool(m.get("collided")) for m in metrics)),
            "mae": _mean([float(m["mae"]) for m in successes]),
            "perpendicular_mae": _mean([tracking_error(m) for m in successes]),
            "omega_std": _mean([float(m["omega_std"]) for m in successes])}


def _number(value: float, digits: int) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "-"


def format_randomised(results: dict[str, list[WorldRun]]) -> str:
    """Markdown: per family and controller, then the verdict and every failed world."""
    lines = ["| family | controller | worlds | success | collisions | MAE [m] | perp. MAE [m] | "
             "omega_std [rad/s] | vs baseline |", "|---|---|---|---|---|---|---|---|---|"]
    failures: list[str] = []
    for family, runs in results.items():
        if not runs:
            continue
        verdict = compare([run.metrics["nmpc"] for run in runs],
                          [run.metrics["baseline"] for run in runs]).verdict
        for controller in CONTROLLER_NAMES:
            row = family_summary(runs, controller)
            lines.append(
                f"| {family} | {controller} | {int(row['runs'])} | "
                f"{_number(100 * row['success_rate'], 0)}% | {int(row['collisions'])} | "
                f"{_number(row['mae'], 3)} | {_number(row['perpendicular_mae'], 3)} | "
                f"{_number(row['omega_std'], 3)} | "
                f"{verdict if controller == 'nmpc' else ''} |")
        for run in runs:
            failed = [_failure(run, name) for name in CONTROLLER_NAMES
                      if not run.metrics[name].get("success")]
            if failed:
                failures.append(f"- {run.scenario.name} ({', '.join(failed)}): "
                                + describe_drawn(run.scenario))
    lines.append("MAE (the paper's, y at the rover's world x), perp. MAE (from the centre line "
                 "where the rover is; the verdict's) and omega_std: means over the successful "
                 "runs.")
    if failures:
        lines += ["", "Failed worlds (drawn parameters):", *failures]
    return "\n".join(lines)


def _failure(run: WorldRun, controller: str) -> str:
    """How a controller failed a world, with the guard's share of it when known."""
    text = f"{controller} {run.outcomes[controller]}"
    blocked = run.metrics[controller].get("guard_blocked_fraction")
    if isinstance(blocked, float) and blocked > 0.0:
        text += f", guard blocked {100 * blocked:.0f}% of ticks"
    return text


def describe_drawn(scenario: Scenario) -> str:
    drawn = dict(scenario.drawn)
    drawn["row.length"] = f"{scenario.row.length:.4g}"  # as driven, after any cut
    return ", ".join(f"{key}={value}" for key, value in sorted(drawn.items()))


def summary_document(results: dict[str, list[WorldRun]]) -> dict[str, Any]:
    """The results as JSON: per world its drawn parameters, outcomes and metrics."""
    return {family: [{"scenario": run.scenario.name, "drawn": dict(run.scenario.drawn),
                      "outcomes": run.outcomes,
                      "metrics": {name: {k: v for k, v in metrics.items()
                                         if isinstance(v, bool | int | float | str)}
                                  for name, metrics in run.metrics.items()}}
                     for run in runs] for family, runs in results.items()}
