"""`vineyard-nav eval`: the scenario suite over seeds (Table I style), or the fault table."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from vineyard_nav.tools.evaluation.closed_loop import ClosedLoopOptions, run_closed_loop
from vineyard_nav.tools.evaluation.table import format_table

SUITE = ("straight_1p5", "curved_1p5", "straight_2p5", "pergola_4", "narrow_right_lane",
         "missing_30", "slope_grass", "obstacle_in_row", "target_box", "misaligned_start")


def run_suite(scenarios, seeds: int, output: Path, lockstep: bool = False,
              ) -> dict[str, list[dict[str, Any]]]:
    """Each scenario over seeds through the live node graph, or in simulated lock-step."""
    rows: dict[str, list[dict[str, Any]]] = {}
    runs = [(name, seed) for name in scenarios for seed in range(seeds)]
    with tqdm(runs, desc="eval", unit="run") as bar:
        for name, seed in bar:
            bar.set_postfix_str(f"{name} seed {seed}")
            if lockstep:
                from vineyard_nav.tools.evaluation.lockstep import LockstepOptions, run_lockstep

                result = run_lockstep(LockstepOptions(scenario=name, seed=seed,
                                                      output=output))
            else:
                result = run_closed_loop(ClosedLoopOptions(
                    scenario=name, seed=seed, output=output / f"{name}_{seed}"))
            rows.setdefault(name, []).append(result.metrics)
            if "turn_times" in result.metrics:  # a multi-row mission: per lane and turn
                from vineyard_nav.tools.evaluation.multirow import describe_multirow

                tqdm.write(describe_multirow(f"{name} seed {seed}", result.metrics))
            tqdm.write(f"{name} seed {seed}: {result.outcome}, MAE "
                       f"{result.metrics['mae']:.3f} m, v_avg {result.metrics['v_avg']:.3f}")
    return rows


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
                              result.outcome))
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
    scenarios = arguments.scenarios or SUITE
    lockstep = getattr(arguments, "lockstep", False)
    rows = run_suite(scenarios, arguments.seeds, output, lockstep=lockstep)
    if lockstep:
        print("lock-step in simulated time: no DDS, no wall clock, "
              "capture-to-command latency 0.05 s")
    print(format_table(rows))
    if any("turn_times" in run for runs in rows.values() for run in runs):
        from vineyard_nav.tools.evaluation.multirow import format_multirow_table

        print(format_multirow_table(rows))
    (output / "suite.json").write_text(json.dumps(rows, indent=2, default=float))
    print(f"wrote {output / 'suite.json'} and a plot per run in {output} "
          f"({time.monotonic() - started:.0f} s)")
    ok = all(run["success"] for runs in rows.values() for run in runs)
    return 0 if ok else 1
