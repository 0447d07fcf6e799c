"""Ours against the naive baseline, run by run on the same worlds and seeds.

An accuracy figure alone says little: a median-of-plants P-controller may do as well on an
easy row. Every suite therefore runs the baseline on the same scenario and seed as the NMPC
stack, and the verdict asks two things of ours: a lower MAE on the runs both complete, and a
success on every run the baseline completes.

The MAE compared is the perpendicular one, the distance from the lane's centre line where the
rover is. The paper's MAE takes the centre line's y at the rover's world x; on a straight row
along x the two are the same number, but on a bend the paper's grows with the row's heading
(by 1 / cos of it, and with any lag along the row), so on a 70 degree arc it judges where the
rover is along the row as much as how centred it is. Both stay in the tables.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

Metrics = dict[str, Any]


@dataclass(frozen=True)
class Comparison:
    """Ours vs the baseline over runs paired by seed."""

    pairs: int
    both_succeeded: int
    mae_ours: float  # mean over the runs both complete
    mae_baseline: float
    # Runs the baseline completes and ours does not.
    failed_where_baseline_succeeded: int

    @property
    def beats_on_mae(self) -> bool | None:
        if not self.both_succeeded:
            return None
        return self.mae_ours < self.mae_baseline

    @property
    def succeeds_wherever_baseline_does(self) -> bool:
        return self.failed_where_baseline_succeeded == 0

    @property
    def verdict(self) -> str:
        """One cell: the MAE pair and both tests' answers."""
        mae = ("MAE n/a (no run completed by both)" if self.beats_on_mae is None else
               f"perp. MAE {self.mae_ours:.3f} vs {self.mae_baseline:.3f} "
               f"({'better' if self.beats_on_mae else 'WORSE'}, {self.both_succeeded} runs)")
        success = ("succeeds wherever it does" if self.succeeds_wherever_baseline_does else
                   f"FAILS {self.failed_where_baseline_succeeded} run(s) it completes")
        return f"{mae}; {success}"

    @property
    def won(self) -> bool:
        return self.beats_on_mae is not False and self.succeeds_wherever_baseline_does


def tracking_error(run: Metrics) -> float:
    """The perpendicular MAE [m] where the run measured it, else the paper's MAE."""
    return float(run.get("perpendicular_mae", run["mae"]))


def _success(run: Metrics) -> bool:
    return bool(run.get("success", False))


def compare(ours: Sequence[Metrics], baseline: Sequence[Metrics]) -> Comparison:
    """Pairs the i-th run of each (same scenario, same seed)."""
    pairs = list(zip(ours, baseline, strict=False))
    both = [(a, b) for a, b in pairs if _success(a) and _success(b)]
    failed = sum(1 for a, b in pairs if _success(b) and not _success(a))
    mae_ours = float(np.mean([tracking_error(a) for a, _ in both])) if both else math.nan
    mae_baseline = float(np.mean([tracking_error(b) for _, b in both])) if both else math.nan
    return Comparison(len(pairs), len(both), mae_ours, mae_baseline, failed)


def compare_all(ours: dict[str, list[Metrics]], baseline: dict[str, list[Metrics]]
                ) -> dict[str, Comparison]:
    return {name: compare(runs, baseline.get(name, [])) for name, runs in ours.items()
            if name in baseline}


def summary(comparisons: dict[str, Comparison]) -> str:
    """The suite's verdict in one line."""
    if not comparisons:
        return "no baseline runs: nothing to compare with"
    lost = [name for name, comparison in comparisons.items() if not comparison.won]
    if not lost:
        return (f"vs the naive baseline: better MAE where both succeed and a success wherever "
                f"it succeeds, on all {len(comparisons)} scenario(s)")
    return (f"vs the naive baseline: lost on {len(lost)} of {len(comparisons)} scenario(s): "
            + ", ".join(lost))
