"""What the closed-loop tests share: their rows cut short, and one run of the node graph.

A full-length row takes minutes to drive; a few metres of the same row show the behaviour
a test is about. Every run through DDS gets a domain no other test of the session uses, so
parallel runs never see each other's nodes.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from conftest import next_domain_id
from vineyard_nav.paths import scenario_file
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.tools.evaluation.closed_loop import (
    ClosedLoopOptions,
    ClosedLoopResult,
    run_closed_loop,
)

# An 8 m straight row, 1.5 m wide, the Jackal started a little off its centre line.
SHORT_ROW: dict[str, Any] = {
    "name": "short_straight", "seed": 4, "rover": "jackal", "lane_mode": "centre",
    "row": {"shape": "straight", "length": 8.0, "spacing": 1.5},
    "plants": {"spacing": 1.1, "jitter": 0.08, "canopy_density": 0.8},
    "start": {"along": 0.5, "offset": 0.15, "heading_deg": 5.0}}


def shortened(name: str, length: float) -> Scenario:
    """The scenario of config/scenarios/<name>.yaml with its row cut to `length` metres."""
    scenario = Scenario.from_yaml(scenario_file(name))
    return replace(scenario, row=replace(scenario.row, length=length))


def drive(row: dict[str, Any] | Scenario, output: Path, timeout: float,
          **options: Any) -> ClosedLoopResult:
    """The whole node graph driving the simulated rover along `row` (a scenario or its
    dictionary) on the row's own seed and a private domain; `options` are further
    ClosedLoopOptions fields."""
    scenario = row if isinstance(row, Scenario) else Scenario.from_dict(row)
    return run_closed_loop(ClosedLoopOptions(
        scenario=scenario, seed=scenario.seed, timeout=timeout, output=output,
        domain_id=next_domain_id(), **options))
