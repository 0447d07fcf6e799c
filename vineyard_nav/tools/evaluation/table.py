"""Tables shaped like the paper's Table I: one row per scenario, mean +- std per metric."""

from __future__ import annotations

from typing import Any

from vineyard_nav.core.metrics import aggregate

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
)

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
    if value is None:
        return "-"
    mean, std = value
    return f"{mean:.{digits}f}±{std:.{digits}f}"


def format_table(rows: dict[str, list[dict[str, Any]]], include_paper: bool = True,
                 extras: bool = True) -> str:
    """Markdown table: scenario | paper columns | (extra columns)."""
    columns = PAPER_COLUMNS + (EXTRA_COLUMNS if extras else ())
    lines = ["| scenario | runs | " + " | ".join(title for _, title, _ in columns) + " |",
             "|---|---|" + "---|" * len(columns)]
    for name, runs in rows.items():
        table = aggregate(runs)
        cells = [_cell(table.get(key), digits) for key, _, digits in columns]
        lines.append(f"| {name} | {len(runs)} | " + " | ".join(cells) + " |")
    if include_paper:
        for name, table in PAPER_ROWS.items():
            cells = [_cell(table.get(key), digits) for key, _, digits in columns]
            lines.append(f"| {name} | - | " + " | ".join(cells) + " |")
    return "\n".join(lines)
