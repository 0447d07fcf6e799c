"""Tables shaped like the paper's Table I: one row per scenario, mean +- std per metric."""

from __future__ import annotations

import math
from typing import Any

from vineyard_nav.core.metrics import aggregate
from vineyard_nav.tools.evaluation.comparison import Comparison

PAPER_COLUMNS = (
    ("clearance_time", "Clearance time [s]", 3),
    ("cumulative_heading_average", "Cum. gamma_avg [rad]", 3),
    ("v_avg", "v_avg [m/s]", 3),
    ("omega_std", "omega_std [rad/s]", 3),
    ("mae", "MAE [m]", 3),
    ("mse", "MSE [m^2]", 4),
)
EXTRA_COLUMNS = (
    ("success", "success", 2),
    ("perpendicular_mae", "perp. MAE [m]", 3),
    ("heading_std", "gamma_std [rad]", 3),
    ("min_clearance", "min clear. [m]", 2),
    ("command_rate", "cmd [Hz]", 1),
    ("latency_p95_ms", "capture lat. p95 [ms]", 1),
    ("frame_delay_p95_ms", "of it sim p95 [ms]", 1),
    ("pipeline_latency_p95_ms", "cloud-to-cmd p95 [ms]", 1),
    ("nmpc_median_ms", "solve med. [ms]", 1),
    ("nmpc_p95_ms", "solve p95 [ms]", 1),
    ("nmpc_fallbacks", "solver fallbacks", 1),
)
BASELINE_SUFFIX = " [baseline]"

# The paper's Table I, PCD camera rows, for the same columns.
PAPER_ROWS = {
    "straight (paper, PCD cam)": {"clearance_time": (52.586, 4.130),
                                  "cumulative_heading_average": (0.045, 0.001),
                                  "v_avg": (0.377, 0.019), "omega_std": (0.038, 0.001),
                                  "mae": (0.048, 0.005), "mse": (0.003, 0.001)},
    "curved (paper, PCD cam)": {"clearance_time": (52.157, 0.673),
                                "cumulative_heading_average": (0.002, 0.002),
                                "v_avg": (0.393, 0.002), "omega_std": (0.041, 0.003),
                                "mae": (0.068, 0.004), "mse": (0.007, 0.001)},
}


def _cell(value: tuple[float, float] | None, digits: int) -> str:
    if value is None or not math.isfinite(value[0]):
        return "-"
    mean, std = value
    return f"{mean:.{digits}f}±{std:.{digits}f}"


def format_table(rows: dict[str, list[dict[str, Any]]], include_paper: bool = True,
                 extras: bool = True, baseline: dict[str, list[dict[str, Any]]] | None = None,
                 comparisons: dict[str, Comparison] | None = None) -> str:
    """Markdown table: scenario | paper columns | (extra columns) | (vs baseline).

    With baseline, each scenario's row is followed by the baseline's row from the same
    worlds and seeds; with comparisons, ours carries the verdict against it.
    """
    columns = PAPER_COLUMNS + (EXTRA_COLUMNS if extras else ())
    verdicts = comparisons is not None
    titles = [title for _, title, _ in columns] + (["vs baseline"] if verdicts else [])
    lines = ["| scenario | runs | " + " | ".join(titles) + " |",
             "|---|---|" + "---|" * len(titles)]

    def line(name: str, runs: list[dict[str, Any]], verdict: str | None) -> str:
        table = aggregate(runs)
        cells = [_cell(table.get(key), digits) for key, _, digits in columns]
        if verdicts:
            cells.append(verdict or "")
        return f"| {name} | {len(runs)} | " + " | ".join(cells) + " |"

    for name, runs in rows.items():
        comparison = (comparisons or {}).get(name)
        lines.append(line(name, runs, comparison.verdict if comparison else "-"))
        if baseline is not None and name in baseline:
            lines.append(line(name + BASELINE_SUFFIX, baseline[name], ""))
    if include_paper:
        for name, table in PAPER_ROWS.items():
            cells = [_cell(table.get(key), digits) for key, _, digits in columns]
            cells += [""] if verdicts else []
            lines.append(f"| {name} | - | " + " | ".join(cells) + " |")
    return "\n".join(lines)
