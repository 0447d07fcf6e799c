"""A multi-row mission over DDS is judged from the ground truth and supervisor/progress alone:
each sample takes the row and phase last published before it, and a turn lasts from the
phase leaving in_row to its return."""

from __future__ import annotations

import numpy as np

from vineyard_nav.sim.rover import LOG_DTYPE
from vineyard_nav.supervision.supervisor_config import SupervisorConfig
from vineyard_nav.tools.evaluation.multirow import from_progress, planned_lanes


def progress(row: int, done: int, phase: str, failed: str = "") -> dict:
    return {"row_index": row, "rows_done": done, "phase": phase, "mission_failed": failed}


def samples(times) -> np.ndarray:
    log = np.zeros(len(times), dtype=LOG_DTYPE)
    log["time"] = times
    log["x"] = np.arange(len(times), dtype=float)
    return log


def test_each_sample_takes_the_last_progress_before_it_and_turns_are_timed():
    config = SupervisorConfig(rows_to_traverse=3, first_turn="right")
    messages = [(0.0, progress(0, 0, "in_row")), (10.0, progress(0, 1, "exiting")),
                (12.0, progress(0, 1, "turning")), (20.0, progress(1, 1, "in_row")),
                (30.0, progress(1, 2, "exiting")), (41.0, progress(2, 2, "in_row"))]
    trace, record = from_progress(samples([1.0, 11.0, 19.9, 20.5, 35.0, 45.0]), messages,
                                  config)
    assert trace.row == [0, 0, 0, 1, 1, 2]
    assert trace.phase == ["in_row", "exiting", "turning", "in_row", "exiting", "in_row"]
    assert record.turn_times == [(10.0, 20.0), (30.0, 41.0)]
    assert record.rows_done == 2 and record.mission_failed == ""
    assert planned_lanes(record.config) == [0, -1, -2]


def test_a_failed_turn_is_recorded_with_its_reason_and_never_counted_as_done():
    config = SupervisorConfig(rows_to_traverse=2)
    messages = [(0.0, progress(0, 0, "in_row")), (5.0, progress(0, 1, "entering")),
                (9.0, progress(0, 1, "failed", "next lane not found"))]
    trace, record = from_progress(samples([0.5, 6.0, 9.5]), messages, config)
    assert trace.phase == ["in_row", "entering", "failed"]
    assert record.turn_times == [] and record.mission_failed == "next lane not found"


def test_samples_before_the_first_progress_are_in_the_first_row():
    trace, _ = from_progress(samples([0.0, 0.1]), [(0.5, progress(0, 0, "in_row"))],
                             SupervisorConfig(rows_to_traverse=2))
    assert trace.row == [0, 0] and trace.phase == ["in_row", "in_row"]
