"""Closed loop through real DDS: the simulator here, every navigation node its own process.

A short straight row keeps this inside CI's budget; `vineyard-nav eval` runs the full suite.
"""

import pytest

from closed_loop_runs import SHORT_ROW, drive
from conftest import assert_robot_commands_within_limits


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    return drive(SHORT_ROW, tmp_path_factory.mktemp("closed_loop"), timeout=120.0)


def test_rover_completes_the_row_without_collision(short_run):
    metrics = short_run.metrics
    assert short_run.outcome == "goal_reached", (short_run.events, metrics)
    assert metrics["success"] and not metrics["collided"], metrics
    assert metrics["min_clearance"] > 0.05, metrics
    # A loose bound: this checks the loop is stable on a shared 2-core CI machine; the
    # accuracy figures come from `vineyard-nav eval`, not from this test.
    assert metrics["mae"] < 0.15, metrics
    # The speed follows the camera rate the machine sustains: at load 11 the simulator
    # delivered 2.2 frames/s and the rover still finished at 0.19 m/s, centred and clear.
    assert metrics["v_avg"] > 0.12, metrics


def test_every_command_the_robot_got_was_finite_and_within_limits(short_run):
    assert_robot_commands_within_limits(short_run.commands, fewest=100)


def test_run_leaves_a_plot_and_metrics(short_run):
    assert short_run.plot is not None and short_run.plot.stat().st_size > 10_000
    assert (short_run.plot.parent / "metrics.json").is_file()


def test_the_pipeline_latency_is_measured_and_is_part_of_the_capture_latency(short_run):
    """Arrival at the row detector comes after capture: a per-frame match that went wrong
    (a stamp mix-up between row/frame_arrival and the commands) would break this order."""
    metrics = short_run.metrics
    pipeline, capture = metrics["pipeline_latency_median_ms"], metrics["latency_median_ms"]
    assert 0.0 < pipeline < capture, metrics
    assert metrics["pipeline_latency_p95_ms"] >= pipeline, metrics
