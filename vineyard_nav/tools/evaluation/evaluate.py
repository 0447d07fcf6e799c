"""`vineyard-nav eval`: the scenario suite over seeds (Table I style), or the fault table."""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from vineyard_nav.paths import scenario_file
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.tools.evaluation.closed_loop import ClosedLoopOptions, run_closed_loop
from vineyard_nav.tools.evaluation.comparison import compare_all, summary
from vineyard_nav.tools.evaluation.table import format_table

SUITE = ("straight_1p5", "curved_1p5", "straight_2p5", "pergola_4", "narrow_right_lane",
         "missing_30", "slope_grass", "obstacle_in_row", "target_box", "misaligned_start",
         "person_steps_out", "sensor_blackout", "crate_in_headland", "lidar_off_heading")
# Scenarios whose world is ordinary but whose sensor fails for a while: (seconds after the
# rover first moves, how long, the simulator's fault). Every depth pixel invalid for 3 s
# mid-row: the rover may drive at most 0.5 m blind, stop, resume and complete the row.
SCENARIO_FAULTS = {"sensor_blackout": (8.0, 3.0, "invalid_depth")}


def closed_loop_faults(name: str) -> list:
    """The fault schedule of a scenario for the live loop (simulator parameters)."""
    if name not in SCENARIO_FAULTS:
        return []
    start, duration, fault = SCENARIO_FAULTS[name]
    return [(start, {f"fault_{fault}": True}), (start + duration, {f"fault_{fault}": False})]


def lockstep_faults(name: str) -> list:
    """The same schedule for the simulated-time loop (SensorFaults windows)."""
    if name not in SCENARIO_FAULTS:
        return []
    start, duration, fault = SCENARIO_FAULTS[name]
    return [(start, start + duration, {fault: True})]


def run_controller(scenario: str | Scenario, seed: int, controller: str, output: Path,
                   lockstep: bool = False, speed: float | None = None,
                   render_at_idle: bool = True) -> tuple[str, dict[str, Any]]:
    """One run of one controller ("nmpc" or "baseline"): (outcome, metrics). speed: a v_max
    [m/s] with the settings it implies (core.speed_settings), else the config's 0.4;
    render_at_idle: the live loop's camera renders at SCHED_IDLE (ClosedLoopOptions)."""
    from vineyard_nav.core.speed_settings import (
        lockstep_overrides,
        node_parameters,
        speed_settings,
    )

    settings = speed_settings(speed) if speed is not None else None
    name = scenario if isinstance(scenario, str) else scenario.name
    if lockstep:
        from vineyard_nav.tools.evaluation.lockstep import run_baseline_lockstep, run_lockstep
        from vineyard_nav.tools.evaluation.lockstep_options import LockstepOptions

        run = run_baseline_lockstep if controller == "baseline" else run_lockstep
        result = run(LockstepOptions(scenario=scenario, seed=seed,
                                     faults=lockstep_faults(name), output=output,
                                     **(lockstep_overrides(settings) if settings else {})))
    else:
        suffix = "_baseline" if controller == "baseline" else ""
        result = run_closed_loop(ClosedLoopOptions(
            scenario=scenario, seed=seed, output=output / f"{name}_{seed}{suffix}",
            controller=controller, still_limit=5.0 if controller == "baseline" else 0.0,
            faults=closed_loop_faults(name), render_at_idle_priority=render_at_idle,
            node_parameters=node_parameters(settings) if settings else {}))
    return result.outcome, result.metrics


@dataclass
class SuiteRuns:
    """Each scenario's runs over seeds, ours and the baseline's, the i-th of each on the
    same world and seed."""

    ours: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    baseline: dict[str, list[dict[str, Any]]] = field(default_factory=dict)


def speed_label(name: str, speed: float | None, speeds: tuple[float | None, ...]) -> str:
    """The scenario's row name: with several speeds in one run, the speed is part of it."""
    if len(speeds) < 2:
        return name
    return f"{name} @ {speed:g} m/s" if speed is not None else f"{name} @ config"


def shortened(name: str, max_row_length: float | None) -> str | Scenario:
    """The named scenario, its rows cut to max_row_length [m] when they are longer, an S
    curve's amplitude scaled with the cut so its bend stays as tight as drawn (the
    randomised worlds are cut the same way)."""
    from vineyard_nav.tools.evaluation.randomised import shortened as cut_row

    if max_row_length is None:
        return name
    scenario = Scenario.from_yaml(scenario_file(name))
    cut = cut_row(scenario, max_row_length)
    return name if cut is scenario else cut


def run_suite(scenarios, seeds: int, output: Path, lockstep: bool = False,
              baseline: bool = True, speed: float | None = None,
              speeds: tuple[float | None, ...] | None = None,
              max_row_length: float | None = None, render_at_idle: bool = True) -> SuiteRuns:
    """Each scenario over seeds through the live node graph, or in simulated lock-step; with
    baseline, the naive baseline right after ours on the same world and seed; speed: a
    v_max [m/s] with the settings it implies (core.speed_settings), else the config's 0.4;
    max_row_length: rows cut to this length [m] for a quick run.

    speeds: several v_max in one run, each scenario's row named with its speed; the speeds
    of one world and seed run one after the other, so they share the machine's load.
    """
    suite = SuiteRuns()
    speeds = tuple(speeds) if speeds else (speed,)
    controllers = ("nmpc", "baseline") if baseline else ("nmpc",)
    runs = [(name, seed, v_max, controller) for name in scenarios for seed in range(seeds)
            for v_max in speeds for controller in controllers]
    with tqdm(runs, desc="eval", unit="run") as bar:
        for name, seed, v_max, controller in bar:
            label = speed_label(name, v_max, speeds)
            bar.set_postfix_str(f"{label} seed {seed} {controller}")
            directory = output if len(speeds) < 2 else output / f"speed_{v_max}"
            outcome, metrics = run_controller(shortened(name, max_row_length), seed,
                                              controller, directory, lockstep, v_max,
                                              render_at_idle)
            rows = suite.baseline if controller == "baseline" else suite.ours
            rows.setdefault(label, []).append(metrics)
            if "turn_times" in metrics:  # a multi-row mission: per lane and turn
                from vineyard_nav.tools.evaluation.multirow import describe_multirow

                tqdm.write(describe_multirow(f"{label} seed {seed} {controller}", metrics))
            tqdm.write(f"{label} seed {seed} {controller}: {outcome}, MAE "
                       f"{metrics['mae']:.3f} m, v_avg {metrics['v_avg']:.3f}")
    return suite


def run_faults(output: Path, scenario: str = "straight_1p5") -> list[dict[str, Any]]:
    from vineyard_nav.tools.evaluation.faults import FAULT_CASES, judge

    rows = []
    with tqdm(FAULT_CASES, desc="faults", unit="case") as bar:
        for case in bar:
            bar.set_postfix_str(case.name)
            result = run_closed_loop(ClosedLoopOptions(
                scenario=scenario, seed=0, output=output / case.name.replace(" ", "_"),
                faults=list(case.schedule), node_parameters=case.node_parameters,
                timeout=case.timeout))
            rows.append(judge(case, result.samples, result.commands, result.events,
                              result.outcome, result.metrics.get("min_clearance", math.nan)))
    return rows


def main(arguments: argparse.Namespace) -> int:
    started = time.monotonic()
    output: Path = arguments.output
    output.mkdir(parents=True, exist_ok=True)
    if arguments.suite == "faults" and arguments.soak > 0:
        from vineyard_nav.tools.evaluation.soak import format_soak, run_soak

        samples = run_soak(arguments.soak, output / "soak")
        print(format_soak(samples))
        (output / "soak.json").write_text(json.dumps(samples, indent=2, default=float))
        return 0
    if arguments.suite == "faults":
        from vineyard_nav.tools.evaluation.faults import format_faults

        rows = run_faults(output)
        print(format_faults(rows))
        (output / "faults.json").write_text(json.dumps(rows, indent=2, default=float))
        print(f"wrote {output / 'faults.json'} in {time.monotonic() - started:.0f} s")
        return 0 if all(row["pass"] for row in rows) else 1
    lockstep = getattr(arguments, "lockstep", False)
    if lockstep:
        print("lock-step in simulated time: no DDS, no wall clock, "
              "capture-to-command latency 0.05 s")
    if getattr(arguments, "randomised", 0) > 0:
        return _randomised(arguments, output, lockstep, started)
    scenarios = arguments.scenarios or SUITE
    baseline = getattr(arguments, "baseline", True)
    speeds = _speeds(getattr(arguments, "speed", None))
    suite = run_suite(scenarios, arguments.seeds, output, lockstep=lockstep, baseline=baseline,
                      speeds=speeds, max_row_length=getattr(arguments, "max_row_length", None),
                      render_at_idle=getattr(arguments, "render_at_idle", True))
    if speeds != (None,):
        given = ", ".join(f"{v:g}" for v in speeds if v is not None)
        print(f"v_max {given} m/s with the settings each implies (core.speed_settings)")
    comparisons = compare_all(suite.ours, suite.baseline) if baseline else None
    print(format_table(suite.ours, baseline=suite.baseline if baseline else None,
                       comparisons=comparisons))
    if any("turn_times" in run for runs in suite.ours.values() for run in runs):
        from vineyard_nav.tools.evaluation.multirow import format_multirow_table

        print(format_multirow_table(suite.ours))
    if comparisons is not None:
        print(summary(comparisons))
    (output / "suite.json").write_text(json.dumps(
        {"nmpc": suite.ours, "baseline": suite.baseline}, indent=2, default=float))
    print(f"wrote {output / 'suite.json'} in {output} ({time.monotonic() - started:.0f} s)")
    ok = all(run["success"] for runs in suite.ours.values() for run in runs)
    return 0 if ok else 1


def _speeds(given) -> tuple[float | None, ...]:
    """--speed as a tuple: none given is the config's own (None); one number or several."""
    if given is None:
        return (None,)
    if isinstance(given, int | float):
        return (float(given),)
    return tuple(float(v) for v in given) or (None,)


def _randomised(arguments: argparse.Namespace, output: Path, lockstep: bool,
                started: float) -> int:
    from vineyard_nav.sim.families import FAMILIES
    from vineyard_nav.tools.evaluation.randomised import (
        format_randomised,
        run_randomised,
        summary_document,
    )

    families = arguments.families or list(FAMILIES)
    unknown = sorted(set(families) - set(FAMILIES))
    if unknown:
        print(f"vineyard-nav eval: unknown families {unknown}; known: {list(FAMILIES)}")
        return 2

    def runner(scenario: Scenario, controller: str) -> tuple[str, dict[str, Any]]:
        return run_controller(scenario, scenario.seed, controller, output, lockstep)

    results = run_randomised(families, arguments.randomised, runner,
                             getattr(arguments, "max_row_length", None))
    print(format_randomised(results))
    (output / "randomised.json").write_text(json.dumps(summary_document(results), indent=2,
                                                       default=float))
    print(f"wrote {output / 'randomised.json'} ({time.monotonic() - started:.0f} s)")
    ok = all(run.metrics["nmpc"].get("success") for runs in results.values() for run in runs)
    return 0 if ok else 1
