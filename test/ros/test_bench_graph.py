"""`vineyard-nav bench graph` in its quick mode: a short recorded stream through the six
live nodes reports every figure the README table needs, and leaves nothing in the repo."""

from __future__ import annotations

import math

from conftest import REPOSITORY
from vineyard_nav.tools.benchmarks.bench_graph import CASES, bench_graph, format_graph

FIELDS = ("frames_published", "frames_processed", "frames_per_second", "frames_rejected",
          "frames_dropped_in_transport", "nmpc_commands_per_second",
          "supervisor_commands_per_second", "pipeline_latency_median_ms",
          "pipeline_latency_p95_ms", "transport_p95_ms", "fit_p95_ms", "cpu_percent")


def test_the_quick_graph_bench_reports_every_field(ros_domain):
    before = set(REPOSITORY.iterdir())
    result = bench_graph(quick=True, cases=CASES[:1], duration=2.0)
    (row,) = result["rows"]
    assert set(FIELDS) <= set(row)
    assert row["frames_published"] >= 20
    assert row["frames_processed"] > 0
    assert row["nmpc_commands_per_second"] > 0
    assert math.isfinite(row["pipeline_latency_p95_ms"])
    assert {"row_detector", "nmpc_controller", "fallback_controller", "target_detector",
            "target_approach", "supervisor"} <= set(row["cpu_percent"])
    assert row["meets_targets"] is None  # the baseline has no targets of its own
    assert "cloud 424x240 15 Hz" in format_graph(result)
    # Where a frame's CPU goes, the NMPC's solve included: a 15 Hz camera is solved frame by
    # frame under the 20 Hz control rate.
    (costs,) = result["frame_costs"]
    assert costs["fit"] > 0.0 and costs["nmpc"] > 0.0
    assert costs["nmpc_solves_per_second"] == 15.0
    assert set(REPOSITORY.iterdir()) == before  # the bags stay in a temporary directory
