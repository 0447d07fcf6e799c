"""The naive baseline drives the simulated rover: in lock-step, over DDS, and in the eval."""

from __future__ import annotations

import json

from closed_loop_runs import shortened
from vineyard_nav.cli import main as cli_main
from vineyard_nav.tools.evaluation.lockstep import describe, run_baseline_lockstep
from vineyard_nav.tools.evaluation.lockstep_options import LockstepOptions


def test_lockstep_baseline_reaches_the_end_of_a_short_straight_row():
    result = run_baseline_lockstep(LockstepOptions(scenario=shortened("straight_1p5", 6.0),
                                                   time_limit=40.0))
    assert result.outcome == "goal_reached", describe(result)
    assert result.metrics["success"]
    assert result.metrics["mae"] < 0.1, describe(result)
    assert result.metrics["v_avg"] > 0.3, describe(result)


def test_lockstep_baseline_is_deterministic_for_a_seed():
    options = LockstepOptions(scenario=shortened("straight_1p5", 3.0), seed=2, time_limit=6.0)
    first, second = run_baseline_lockstep(options), run_baseline_lockstep(options)
    assert first.metrics["mae"] == second.metrics["mae"]


def test_the_baseline_node_alone_drives_the_simulator_over_dds(ros_domain, tmp_path):
    from vineyard_nav.tools.evaluation.closed_loop import ClosedLoopOptions, run_closed_loop

    result = run_closed_loop(ClosedLoopOptions(
        scenario=shortened("straight_1p5", 6.0), output=tmp_path, controller="baseline",
        still_limit=5.0, timeout=60.0, domain_id=ros_domain))
    assert result.outcome == "goal_reached", result.events
    assert result.metrics["mae"] < 0.15
    assert len(result.commands) > 50  # one Twist per camera frame


def test_eval_randomised_lockstep_prints_both_controllers_per_family(tmp_path, capsys):
    code = cli_main(["eval", "--randomised", "1", "--lockstep", "--families", "straight",
                     "--max-row-length", "6", "--output", str(tmp_path)])
    text = capsys.readouterr().out
    assert code in (0, 1)  # 1: ours failed a world; the table says which
    assert "| straight | nmpc | 1 |" in text and "| straight | baseline | 1 |" in text
    document = json.loads((tmp_path / "randomised.json").read_text())
    world = document["straight"][0]
    assert world["scenario"] == "straight_0000"
    assert set(world["outcomes"]) == {"nmpc", "baseline"}
    assert world["outcomes"]["baseline"] == "goal_reached"
    assert world["drawn"]["row.spacing"]
