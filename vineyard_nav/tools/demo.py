"""`vineyard-nav demo`: the whole node graph driving the simulated rover down one row, or
through a block scenario's multi-row mission (with its top view)."""

from __future__ import annotations

import argparse
import time

from vineyard_nav.tools.evaluation.closed_loop import ClosedLoopOptions, run_closed_loop
from vineyard_nav.tools.evaluation.table import format_table

ROW_TIMEOUT = 150.0  # [s] of wall clock for each row of the mission, its turn included


def _progress_bar():
    from tqdm import tqdm

    bar = tqdm(total=100, desc="row", unit="%", leave=False,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}")

    def update(fraction: float) -> None:
        bar.n = round(100 * fraction)
        bar.refresh()

    return bar, update


def lockstep_demo(arguments: argparse.Namespace) -> int:
    """The core in simulated time: the whole mission, with the multi-row measures and plot."""
    from vineyard_nav.tools.evaluation.lockstep import describe, run_lockstep
    from vineyard_nav.tools.evaluation.lockstep_options import LockstepOptions
    from vineyard_nav.tools.evaluation.multirow import describe_multirow

    started = time.monotonic()
    print(f"vineyard-nav demo (lock-step, simulated time): scenario {arguments.scenario}, "
          f"seed {arguments.seed}", flush=True)
    result = run_lockstep(LockstepOptions(scenario=arguments.scenario, seed=arguments.seed,
                                          output=arguments.output))
    metrics = result.metrics
    if "turn_times" in metrics:
        print(describe_multirow(result.scenario.name, metrics))
        print(f"plot: {arguments.output}/{result.scenario.name}_seed_{result.scenario.seed}"
              "_multirow.png")
    else:
        print(describe(result))
    print(f"outcome: {result.outcome}; wall time {time.monotonic() - started:.0f} s")
    return 0 if metrics["success"] else 1


def main(arguments: argparse.Namespace) -> int:
    if getattr(arguments, "lockstep", False):
        return lockstep_demo(arguments)
    from vineyard_nav.tools.evaluation.closed_loop import resolve_scenario
    from vineyard_nav.tools.evaluation.multirow import describe_multirow, mission_settings

    started = time.monotonic()
    rows = mission_settings(resolve_scenario(arguments.scenario, arguments.seed)).get(
        "rows_to_traverse", 1)
    timeout = arguments.timeout if arguments.timeout is not None else ROW_TIMEOUT * rows
    print(f"vineyard-nav demo: scenario {arguments.scenario}, seed {arguments.seed}; starting "
          "the simulator and the node graph (row_detector, nmpc_controller, "
          "fallback_controller, target_detector, target_approach, supervisor)", flush=True)
    bar, update = _progress_bar()
    try:
        result = run_closed_loop(ClosedLoopOptions(
            scenario=arguments.scenario, seed=arguments.seed, timeout=timeout,
            output=arguments.output, on_progress=update))
    finally:
        bar.close()
    metrics = result.metrics
    print(format_table({f"{result.scenario.name} (this run)": [metrics]}))
    print(f"outcome: {result.outcome}; success: {metrics['success']}; collisions: "
          f"{metrics['collided']} {metrics['collision_with']}".rstrip())
    print(f"commands {metrics['command_rate']:.1f} Hz, camera {metrics['camera_rate']:.1f} Hz,"
          f" capture-to-command latency median {metrics['latency_median_ms']:.1f} ms / p95 "
          f"{metrics['latency_p95_ms']:.1f} ms (the simulator's own "
          f"ray cast and encoding before publishing: median "
          f"{metrics.get('frame_delay_median_ms', float('nan')):.1f} / p95 "
          f"{metrics.get('frame_delay_p95_ms', float('nan')):.1f} ms)")
    print(f"cloud-to-command latency, from the cloud's publication to the command's: median "
          f"{metrics.get('pipeline_latency_median_ms', float('nan')):.1f} ms / p95 "
          f"{metrics.get('pipeline_latency_p95_ms', float('nan')):.1f} ms (of it transport "
          f"p95 {metrics.get('transport_p95_ms', float('nan')):.1f} ms); row fit p95 "
          f"{metrics['fit_p95_ms']:.1f} ms, NMPC p95 {metrics['nmpc_p95_ms']:.1f} ms")
    if rows > 1:
        print(describe_multirow(result.scenario.name, metrics))
        print(f"top view of the mission: {result.multirow_plot}")
    print(f"plot: {result.plot}\nmetrics: {arguments.output / 'metrics.json'}\n"
          f"node logs: {arguments.output / 'logs'}\n"
          f"wall time {time.monotonic() - started:.0f} s")
    return 0 if metrics["success"] else 1


