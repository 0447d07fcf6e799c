"""`vineyard-nav bench ...`: every figure is measured next to its baseline, in the same run.

The machine is shared and noisy, so absolute milliseconds move between runs; the ratio to
the baseline measured seconds earlier in the same process is the number to compare.
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any


def _limit_threads() -> None:
    """On 2 cores, Open3D's OpenMP pool fights the solver and the other nodes."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def perception(quick: bool) -> tuple[dict[str, Any], str]:
    from vineyard_nav.core.row_fitting import RowFitterConfig
    from vineyard_nav.sim.frames import realistic_row_frame
    from vineyard_nav.tools.benchmarks import bench_perception

    frames: dict[str, list] = {}
    camera_to_base = None
    seeds = range(2 if quick else 6)
    for width, height in ((424, 240), (848, 480)):
        clouds = []
        for seed in seeds:
            points, _, camera_to_base = realistic_row_frame(width, height, seed=seed)
            clouds.append(points)
        frames[f"{width}x{height}"] = clouds
    result = bench_perception.run(frames, camera_to_base, RowFitterConfig(),
                                  repeats=3 if quick else 10)
    return result, bench_perception.format_table(result)


def nmpc(quick: bool) -> tuple[dict[str, Any], str]:
    from vineyard_nav.tools.benchmarks import bench_nmpc

    if quick:
        result = bench_nmpc.run(horizons=(20,), obstacle_counts=(0, 100))
    else:
        result = bench_nmpc.run()
    return result, bench_nmpc.format_table(result)


def replay(quick: bool) -> tuple[dict[str, Any], str]:
    from vineyard_nav.tools.benchmarks.bench_replay import bench_replay, format_bench

    result = bench_replay(quick=quick)
    return result, format_bench(result)


def graph(quick: bool) -> tuple[dict[str, Any], str]:
    from vineyard_nav.tools.benchmarks.bench_graph import bench_graph, format_graph

    result = bench_graph(quick=quick)
    return result, format_graph(result)


BENCHMARKS = {"perception": perception, "nmpc": nmpc, "replay": replay}
# Not in "all": it starts the node graph over DDS, and belongs on a quiet machine.
LIVE_BENCHMARKS = {"graph": graph}


def main(what: str, as_json: bool = False, quick: bool = False) -> int:
    _limit_threads()
    names = list(BENCHMARKS) if what == "all" else [what]
    benchmarks = {**BENCHMARKS, **LIVE_BENCHMARKS}
    results = {}
    for name in names:
        if not as_json:
            print(f"== bench {name} ==", flush=True)
        result, table = benchmarks[name](quick)
        results[name] = result
        if not as_json:
            print(table, flush=True)
    if as_json:
        json.dump(results if what == "all" else results[what], sys.stdout, indent=2,
                  default=float)
        print()
    return 0
