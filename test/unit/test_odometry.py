"""Motion from wheel odometry when it is fresh and sane, from the commands otherwise."""

from __future__ import annotations

import math

import pytest

from vineyard_nav.core.odometry import MotionHistory, Odometer, OdometryConfig


def driven(odometer: Odometer, odometry_speed: float | None, commanded: float,
           until: float = 2.0, rate: float = 50.0) -> None:
    for step in range(int(until * rate) + 1):
        time = step / rate
        odometer.add_command(time, commanded, 0.0)
        if odometry_speed is not None:
            odometer.add_odometry(time, odometry_speed, 0.0)


def test_a_locked_rover_is_seen_standing_by_odometry_though_commanded_to_drive():
    """twist_mux's e-stop lock: we command 0.4 m/s, the wheels stand still."""
    odometer = Odometer()
    driven(odometer, odometry_speed=0.0, commanded=0.4)
    assert odometer.source(0.5, 2.0) == "odometry"
    assert odometer.motion(0.5, 2.0)[0] == pytest.approx(0.0)
    assert odometer.distance(0.5, 2.0) == pytest.approx(0.0)


def test_without_odometry_the_commands_are_integrated():
    odometer = Odometer()
    driven(odometer, odometry_speed=None, commanded=0.4)
    assert odometer.source(0.5, 2.0) == "commands"
    assert odometer.motion(0.5, 2.0)[0] == pytest.approx(0.6, abs=0.01)
    assert odometer.distance(0.5, 2.0) == pytest.approx(0.6, abs=0.01)


def test_stalled_odometry_falls_back_to_the_commands():
    odometer = Odometer(OdometryConfig(timeout=0.25))
    driven(odometer, odometry_speed=0.3, commanded=0.4, until=1.0)
    for step in range(51, 101):  # commands continue, odometry has stopped at 1.0 s
        odometer.add_command(step / 50.0, 0.4, 0.0)
    assert not odometer.odometry_fresh(2.0)
    assert odometer.source(1.5, 2.0) == "commands"
    assert odometer.motion(1.5, 2.0)[0] == pytest.approx(0.2, abs=0.01)
    assert odometer.source(0.2, 0.9) == "odometry"  # that stretch it did measure


def test_nan_and_absurd_odometry_is_refused_with_a_reason():
    odometer = Odometer()
    assert "NaN" in odometer.add_odometry(0.0, math.nan, 0.0)
    assert "out of range" in odometer.add_odometry(0.0, 40.0, 0.0)
    assert odometer.add_odometry(0.0, 0.3, 0.1) is None
    assert odometer.rejected == 2


def test_odometry_that_jumps_back_in_time_starts_afresh():
    odometer = Odometer()
    driven(odometer, odometry_speed=0.3, commanded=0.3, until=1.0)
    odometer.add_odometry(0.1, 0.3, 0.0)
    assert odometer.source(0.5, 0.9) == "commands"


def test_a_motion_history_integrates_each_command_until_the_next_and_counts_forward_only():
    """A quarter turn at 0.5 m/s over pi seconds, then a second in reverse: the arc's end
    pose, and a path length that leaves the reversing out."""
    history = MotionHistory(horizon=10.0)
    history.add(0.0, 0.5, 0.5)
    history.add(math.pi, -0.2, 0.0)
    x, y, theta = history.motion(0.0, math.pi)
    assert (x, y, theta) == pytest.approx((1.0, 1.0, 0.5 * math.pi), abs=1e-6)
    assert history.forward_distance(0.0, math.pi + 1.0) == pytest.approx(0.5 * math.pi)
    assert history.motion(-1.0, 0.0) == (0.0, 0.0, 0.0)  # nothing known before the first


def test_the_command_delay_shifts_only_the_motion_from_the_commands():
    """The wheels follow a command 0.1 s after it is sent; odometry measures the wheels."""
    odometer = Odometer()
    for step in range(101):
        odometer.add_command(step / 50.0, 0.4 if step >= 50 else 0.0, 0.0)
    # Commanded 0.4 m/s from t = 1.0: over [1.0, 1.5] the wheels ran from 1.1 only.
    assert odometer.motion(1.0, 1.5)[0] == pytest.approx(0.2, abs=1e-6)
    assert odometer.motion(1.0, 1.5, command_delay=0.1)[0] == pytest.approx(0.16, abs=1e-6)
    driven(odometer, odometry_speed=0.3, commanded=0.4)
    assert odometer.motion(1.0, 1.5, command_delay=0.1)[0] == pytest.approx(0.15, abs=1e-6)
