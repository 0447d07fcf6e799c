"""Offline replay's fast path (CDR clouds, stages in threads) changes nothing but the speed,
and its background stages keep order, pass errors on and always stop."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from conftest import REPOSITORY
from vineyard_nav.tools.bags import bag_io
from vineyard_nav.tools.replay.offline import run_offline
from vineyard_nav.tools.replay.prefetch import Prefetcher

BAGS = REPOSITORY / "bags"


def _results(records: list[dict]) -> list[dict]:
    """Everything per frame except the timings."""
    return [{k: v for k, v in r.items() if not k.endswith("_ms")} for r in records]


@pytest.fixture
def patient(tmp_path) -> Path:
    """No IPOPT wall-time cap: on a loaded machine a capped solve answers differently from
    run to run, whatever the replay does, and this compares runs exactly."""
    path = tmp_path / "patient.yaml"
    path.write_text("/**:\n  ros__parameters:\n    max_wall_time: 10.0\n"
                    "    standstill_wall_time: 10.0\n")
    return path


@pytest.mark.parametrize("name", ["straight_cloud_mcap", "gappy_velodyne_mcap",
                                  "misaligned_depth_db3"])
def test_fast_replay_gives_the_records_of_plain_rosbags_reading_in_sequence(
        name, patient, monkeypatch):
    fast = run_offline(BAGS / name, params=patient, plots=False, progress=False)
    with monkeypatch.context() as patch:
        calls = []
        patch.setattr(bag_io, "parse_pointcloud2", lambda raw: calls.append(1))
        patch.setattr(bag_io, "cloud_xyz", lambda message: None)  # decode_cloud's copy
        patch.setattr(bag_io.ChunkReader, "open", lambda path, topics: None)  # rosbags' MCAP
        plain = run_offline(BAGS / name, params=patient, plots=False, progress=False,
                            overlap=False)
    assert bool(calls) == (fast.source.kind == "cloud")  # the plain run really used rosbags
    assert len(fast.records) == len(plain.records) > 0
    assert _results(fast.records) == _results(plain.records)
    assert fast.summary["status_counts"] == plain.summary["status_counts"]
    assert fast.snapshot is not None and plain.snapshot is not None
    assert fast.snapshot.index == plain.snapshot.index


# Prefetcher ----------------------------------------------------------------------------------
def test_items_come_in_order_and_the_thread_ends():
    with Prefetcher(range(100), depth=3) as items:
        assert list(items) == list(range(100))
    assert not items._thread.is_alive()


def test_the_producer_stays_at_most_depth_items_ahead():
    produced = []

    def source():
        for index in range(50):
            produced.append(index)
            yield index

    with Prefetcher(source(), depth=2) as items:
        iterator = iter(items)
        assert next(iterator) == 0
        time.sleep(0.3)
        # one taken, two queued, one made and waiting to be queued
        assert len(produced) <= 4


def test_an_error_in_the_source_is_raised_in_the_consumer_after_the_good_items():
    def source():
        yield 1
        yield 2
        raise ValueError("broken bag")

    received = []
    with pytest.raises(ValueError, match="broken bag"), Prefetcher(source()) as items:
        for item in items:
            received.append(item)
    assert received == [1, 2]


@pytest.mark.parametrize("error", [KeyboardInterrupt, RuntimeError])
def test_leaving_early_stops_and_joins_an_endless_source(error):
    def endless():
        count = 0
        while True:
            count += 1
            yield count

    before = threading.active_count()
    with pytest.raises(error), Prefetcher(endless()) as items:
        for item in items:
            if item == 5:
                raise error
    assert not items._thread.is_alive()
    assert threading.active_count() == before


def test_chained_stages_stop_from_the_last_one():
    def slow():
        for index in range(1000):
            time.sleep(0.001)
            yield index

    with Prefetcher(slow()) as first, Prefetcher(x * 2 for x in first) as second:
        for item in second:
            if item >= 10:
                break
    assert not first._thread.is_alive() and not second._thread.is_alive()


def test_iterating_without_entering_is_refused():
    with pytest.raises(RuntimeError, match="enter"):
        list(Prefetcher([1]))
    with pytest.raises(ValueError):
        Prefetcher([1], depth=0)
