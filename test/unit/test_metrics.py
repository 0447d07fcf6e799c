"""The paper's metrics on trajectories whose answers are known by hand."""

import numpy as np
import pytest

from vineyard_nav.core.metrics import RunLog, aggregate, paper_metrics, resample, run_metrics


def straight_log(offset: np.ndarray, angular: np.ndarray, speed: float = 0.4) -> RunLog:
    count = len(offset)
    time = np.arange(count) / 15.0
    x = speed * time
    zeros = np.zeros(count)
    return RunLog(time=time, x=x, y=offset, yaw=zeros, linear=np.full(count, speed),
                  angular=angular, paper_offset=offset, perpendicular_offset=offset,
                  heading_error=zeros, progress=x, clearance=np.full(count, 0.5),
                  goal=(x[-1] + 1.0, 0.0), reached_goal=True)


def test_known_values():
    offset = np.array([0.1, -0.1, 0.2, -0.2])
    angular = np.array([0.1, -0.1, 0.1, -0.1])
    metrics = paper_metrics(straight_log(offset, angular))
    assert metrics["mae"] == pytest.approx(0.15)
    assert metrics["mse"] == pytest.approx((0.01 + 0.01 + 0.04 + 0.04) / 4)
    assert metrics["omega_std"] == pytest.approx(0.1)  # population std (ddof 0)
    assert metrics["v_avg"] == pytest.approx(0.4)
    assert metrics["clearance_time"] == pytest.approx(3 / 15)


def test_heading_average_is_signed_bearing_to_goal():
    log = straight_log(np.full(3, 1.0), np.zeros(3))  # rover 1 m left of the goal line
    metrics = paper_metrics(log)
    assert metrics["cumulative_heading_average"] < 0  # the goal is to the rover's right


def test_resample_to_fifteen_hertz_and_outcome():
    count = 301  # 10 s at 30 Hz
    time = np.arange(count) / 30.0
    log = straight_log(np.zeros(count), np.zeros(count))
    log.time = time
    sampled = resample(log, 15.0)
    assert len(sampled.time) == 151
    metrics = run_metrics(log)
    assert metrics["success"] and not metrics["collided"]


def test_aggregate_mean_and_std():
    table = aggregate([{"mae": 0.01, "success": True}, {"mae": 0.03, "success": False}])
    assert table["mae"] == pytest.approx((0.02, 0.01))
    assert table["success"] == pytest.approx((0.5, 0.5))


def test_mismatched_lengths_raise():
    with pytest.raises(ValueError, match="different lengths"):
        log = straight_log(np.zeros(3), np.zeros(3))
        RunLog(**{**log.__dict__, "x": np.zeros(2)})
