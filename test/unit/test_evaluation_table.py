"""The evaluation's tables: ours beside the baseline, the verdict, the randomised families."""

from __future__ import annotations

import math
from dataclasses import replace

from vineyard_nav.paths import scenario_file
from vineyard_nav.sim.families import draw_scenario
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.tools.evaluation.comparison import compare, compare_all, summary
from vineyard_nav.tools.evaluation.randomised import (
    WorldRun,
    family_summary,
    format_randomised,
    run_randomised,
    shortened,
)
from vineyard_nav.tools.evaluation.table import BASELINE_SUFFIX, format_table


def run(mae: float, success: bool = True, omega_std: float = 0.03, **extra) -> dict:
    return {"mae": mae, "success": success, "collided": False, "omega_std": omega_std,
            "v_avg": 0.38, "clearance_time": 20.0, **extra}


def test_ours_wins_only_with_a_lower_mae_and_no_failure_where_the_baseline_succeeds():
    better = compare([run(0.02), run(0.03)], [run(0.04), run(0.05)])
    assert better.beats_on_mae and better.succeeds_wherever_baseline_does and better.won
    worse = compare([run(0.05), run(0.03)], [run(0.02), run(0.02)])
    assert worse.beats_on_mae is False and not worse.won and "WORSE" in worse.verdict
    failing = compare([run(0.01), run(0.3, success=False)], [run(0.02), run(0.02)])
    assert failing.failed_where_baseline_succeeded == 1 and not failing.won
    assert "FAILS 1" in failing.verdict
    # MAE is compared on the runs both complete only: the failed pair does not count.
    assert failing.both_succeeded == 1 and failing.mae_ours == 0.01


def test_on_a_bend_the_verdict_is_the_perpendicular_mae_not_the_y_at_x_one():
    """A rover centred on an arc whose y-at-x error grows with the row's heading: the paper's
    MAE says worse, the distance from the centre line says better, and the verdict follows
    the distance."""
    ours = [run(0.17, perpendicular_mae=0.05)]
    baseline = [run(0.09, perpendicular_mae=0.08)]
    comparison = compare(ours, baseline)
    assert comparison.beats_on_mae and comparison.mae_ours == 0.05
    assert "perp. MAE 0.050 vs 0.080 (better" in comparison.verdict


def test_nothing_completed_by_both_has_no_mae_verdict():
    comparison = compare([run(0.01, success=False)], [run(0.02, success=False)])
    assert comparison.beats_on_mae is None and math.isnan(comparison.mae_ours)
    assert "n/a" in comparison.verdict and comparison.won


def test_the_table_puts_the_baseline_row_under_ours_with_the_verdict():
    ours = {"straight_1p5": [run(0.02, nmpc_median_ms=12.0, nmpc_p95_ms=20.0,
                                 nmpc_fallbacks=0.0)]}
    baseline = {"straight_1p5": [run(0.04)]}
    comparisons = compare_all(ours, baseline)
    table = format_table(ours, baseline=baseline, comparisons=comparisons)
    lines = table.splitlines()
    assert "vs baseline" in lines[0] and "solve p95 [ms]" in lines[0]
    assert lines[2].startswith("| straight_1p5 | 1 |") and "better" in lines[2]
    assert lines[3].startswith(f"| straight_1p5{BASELINE_SUFFIX} | 1 |")
    assert "20.0±0.0" in lines[2]
    assert all(line.count("|") == lines[0].count("|") for line in lines)
    assert "all 1 scenario" in summary(comparisons)


def test_the_table_without_a_baseline_keeps_its_old_shape():
    table = format_table({"curved_1p5": [run(0.05)]}, include_paper=False)
    assert "vs baseline" not in table and BASELINE_SUFFIX not in table
    assert len(table.splitlines()) == 3


def test_randomised_families_report_rates_means_and_the_failed_worlds_drawn_values():
    outcomes = {("nmpc", 0): (True, 0.02), ("nmpc", 1): (False, 0.2),
                ("baseline", 0): (True, 0.03), ("baseline", 1): (True, 0.04)}

    def runner(scenario, controller):
        success, mae = outcomes[(controller, scenario.seed)]
        blocked = 0.0 if success else 0.8
        return ("goal_reached" if success else "stopped"), run(
            mae, success, guard_blocked_fraction=blocked)

    results = run_randomised(["straight"], 2, runner, max_length=6.0)
    assert all(world.scenario.row.length == 6.0 for world in results["straight"])
    ours = family_summary(results["straight"], "nmpc")
    assert ours["success_rate"] == 0.5 and ours["mae"] == 0.02
    text = format_randomised(results)
    assert "| straight | nmpc | 2 | 50% | 0 | 0.020 |" in text
    assert "| straight | baseline | 2 | 100% | 0 | 0.035 |" in text
    assert "FAILS 1" in text
    failed = [line for line in text.splitlines() if line.startswith("- straight_0001")]
    assert failed and "nmpc stopped, guard blocked 80% of ticks" in failed[0]
    assert "row.spacing=" in failed[0] and "baseline" not in failed[0]


def test_a_cut_row_keeps_an_s_curves_curvature_and_leaves_short_rows_alone():
    world = draw_scenario("straight", 0)
    assert shortened(world, None) is world
    assert shortened(world, 100.0) is world
    s_curve = replace(world, row=replace(world.row, shape="s_curve", length=20.0,
                                         s_curve_amplitude=2.0))
    cut = shortened(s_curve, 10.0)
    assert cut.row.length == 10.0 and cut.row.s_curve_amplitude == 0.5  # A / L^2 kept
    assert WorldRun(cut).scenario is cut


def test_a_named_scenario_is_cut_as_a_drawn_world_is():
    from vineyard_nav.tools.evaluation.evaluate import shortened as shortened_scenario

    assert shortened_scenario("curved_block", None) == "curved_block"
    full = Scenario.from_yaml(scenario_file("curved_block"))
    cut = shortened_scenario("curved_block", full.row.length / 2)
    assert cut.row.length == full.row.length / 2
    assert math.isclose(cut.row.s_curve_amplitude, full.row.s_curve_amplitude / 4)
