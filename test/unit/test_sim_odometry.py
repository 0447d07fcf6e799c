"""Simulated wheel odometry: scale error, skid-steer slip, noise, bias drift, determinism."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vineyard_nav.sim.odometry import WheelOdometry
from vineyard_nav.sim.rover import JACKAL, Rover
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.scenario_sections import OdometrySettings
from vineyard_nav.sim.simulation import Simulation

EXACT = OdometrySettings(linear_scale_error=0.0, yaw_rate_scale_error=0.0, turn_slip=0.0,
                         linear_noise=0.0, yaw_rate_noise=0.0, yaw_rate_bias_walk=0.0)
NOISELESS = dataclasses.replace(OdometrySettings(), linear_noise=0.0, yaw_rate_noise=0.0,
                                yaw_rate_bias_walk=0.0)
DT = 0.02


def run(odometry: WheelOdometry, linear: float, angular: float, seconds: float,
        dt: float = DT) -> None:
    for index in range(round(seconds / dt)):
        odometry.update(linear, angular, dt, (index + 1) * dt)


def drive_rover(odometry: WheelOdometry, commands: list[tuple[float, float, float]]) -> Rover:
    """A rover on open ground driving (v, omega, seconds) legs, its odometry fed each step."""
    rover = Rover(JACKAL)
    now = 0.0
    for v, omega, seconds in commands:
        for _ in range(round(seconds / DT)):
            now += DT
            rover.step(v, omega, DT, now)
            odometry.update(*rover.mean_velocity, DT, now)
    return rover


def test_without_errors_the_odometry_is_the_true_trajectory_from_zero():
    odometry = WheelOdometry(EXACT)
    assert odometry.sample.pose == (0.0, 0.0, 0.0)
    rover = drive_rover(odometry, [(0.5, 0.0, 3.0), (0.4, 0.6, 4.0), (0.3, -0.3, 3.0)])
    state, sample = rover.state, odometry.sample
    assert (sample.x, sample.y) == pytest.approx((state.x, state.y), abs=2e-3)
    assert sample.yaw == pytest.approx(state.yaw, abs=1e-6)
    assert sample.linear == pytest.approx(state.v, abs=0.02)
    assert sample.time == pytest.approx(10.0)


def test_linear_speed_reads_high_by_the_scale_error():
    odometry = WheelOdometry(NOISELESS)
    run(odometry, 0.4, 0.0, 10.0)
    assert odometry.sample.x == pytest.approx(4.0 * 1.015, rel=1e-9)
    assert odometry.sample.linear == pytest.approx(0.4 * 1.015)
    assert odometry.sample.y == pytest.approx(0.0, abs=1e-12)


def test_a_skid_steer_over_reports_rotation_more_the_harder_it_turns():
    ratios = []
    for rate in (0.25, 0.5, 1.0):
        odometry = WheelOdometry(NOISELESS)
        run(odometry, 0.0, rate, 1.0)
        ratios.append(odometry.sample.angular / rate)
    expected = [1.0 + 0.02 + 0.08 * rate for rate in (0.25, 0.5, 1.0)]
    assert ratios == pytest.approx(expected)
    assert ratios[0] < ratios[1] < ratios[2]
    # Turning right is over-reported just as much as turning left.
    odometry = WheelOdometry(NOISELESS)
    run(odometry, 0.0, -0.5, 1.0)
    assert odometry.sample.angular == pytest.approx(-0.5 * ratios[1])


def test_the_twist_is_in_base_link_whatever_the_heading():
    odometry = WheelOdometry(NOISELESS)
    run(odometry, 0.0, math.pi / 2 / 1.06, 1.0)  # turn about 90 degrees on the spot
    run(odometry, 0.5, 0.0, 2.0)
    sample = odometry.sample
    assert sample.linear == pytest.approx(0.5 * 1.015)
    assert sample.yaw == pytest.approx(math.pi / 2 * 1.02 / 1.06 + 0.08 * math.pi / 2 / 1.06
                                       * math.pi / 2 / 1.06, abs=1e-9)
    assert sample.y > 0.9 and abs(sample.x) < 0.2


def test_white_noise_has_the_set_spread_and_vanishes_at_standstill():
    odometry = WheelOdometry(dataclasses.replace(OdometrySettings(), yaw_rate_bias_walk=0.0),
                             np.random.default_rng(3))
    linear, angular = [], []
    for index in range(4000):
        sample = odometry.update(0.4, 0.0, DT, (index + 1) * DT)
        linear.append(sample.linear)
        angular.append(sample.angular)
    assert np.std(linear) == pytest.approx(0.01, rel=0.1)
    assert np.mean(linear) == pytest.approx(0.4 * 1.015, abs=1e-3)
    assert np.std(angular) == pytest.approx(0.01, rel=0.1)
    # At four times the rate each sample is twice as noisy: the same noise per second.
    fast = [odometry.update(0.4, 0.0, DT / 4, 100.0).linear for _ in range(4000)]
    assert np.std(fast) == pytest.approx(0.02, rel=0.1)
    still = [odometry.update(0.0, 0.0, DT, 200.0).linear for _ in range(100)]
    assert still == [0.0] * 100


def test_the_yaw_rate_bias_walks_and_the_heading_drifts_at_standstill():
    settings = dataclasses.replace(OdometrySettings(), yaw_rate_noise=0.0,
                                   yaw_rate_bias_walk=0.001)
    seconds, dt = 60.0, 0.1
    drifts = []
    for seed in range(200):
        odometry = WheelOdometry(settings, np.random.default_rng(seed))
        run(odometry, 0.0, 0.0, seconds, dt)
        drifts.append(odometry.sample.yaw)
    expected = 0.001 * math.sqrt(seconds**3 / 3.0)
    assert np.std(drifts) == pytest.approx(expected, rel=0.2)
    assert abs(np.mean(drifts)) < 0.3 * expected


def test_one_seed_one_odometry():
    def final(seed: int) -> tuple[float, float, float]:
        odometry = WheelOdometry(OdometrySettings(), np.random.default_rng(seed))
        run(odometry, 0.4, 0.2, 5.0)
        return odometry.sample.pose

    assert final(5) == final(5)
    assert final(5) != final(6)


def test_covariances_grow_with_distance_and_leave_the_unobserved_axes_open():
    odometry = WheelOdometry(OdometrySettings())
    first = np.reshape(odometry.sample.pose_covariance, (6, 6))
    run(odometry, 0.5, 0.1, 20.0)
    last = np.reshape(odometry.sample.pose_covariance, (6, 6))
    twist = np.reshape(odometry.sample.twist_covariance, (6, 6))
    assert last[0, 0] > 100 * first[0, 0] and last[5, 5] > first[5, 5]
    assert np.sqrt(last[0, 0]) == pytest.approx(0.005 + 0.02 * 10.0 * 1.015, rel=0.02)
    assert last[2, 2] >= 1e5 and twist[2, 2] >= 1e5
    assert np.count_nonzero(last - np.diag(np.diag(last))) == 0
    assert twist[0, 0] == pytest.approx(0.01**2, rel=0.05)


def test_scenario_section_defaults_validation_and_switch():
    assert Scenario().odometry == OdometrySettings()
    assert Scenario().odometry.enabled and Scenario().odometry.linear_scale_error == 0.015
    scenario = Scenario.from_dict({"odometry": {"turn_slip": 0.2}})
    assert scenario.odometry.turn_slip == 0.2
    with pytest.raises(ValueError, match=r"odometry.turn_slip"):
        Scenario.from_dict({"odometry": {"turn_slip": -0.1}})
    with pytest.raises(ValueError, match=r"odometry: unknown key"):
        Scenario.from_dict({"odometry": {"slip": 0.1}})
    disabled = Simulation.from_scenario(Scenario.from_dict({"odometry": {"enabled": False}}))
    disabled.step(0.3, 0.0, 0.1, 0.1)
    assert disabled.odometry_sample() is None


def test_simulation_steps_the_odometry_without_touching_the_sensor_noise():
    with_odometry = Simulation.from_scenario(Scenario())
    without = Simulation.from_scenario(Scenario.from_dict({"odometry": {"enabled": False}}))
    for index in range(50):
        with_odometry.step(0.4, 0.0, DT, (index + 1) * DT)
        without.step(0.4, 0.0, DT, (index + 1) * DT)
    sample = with_odometry.odometry_sample()
    state = with_odometry.rover.state
    start = with_odometry.world.start_pose()
    assert sample.time == pytest.approx(1.0)
    assert sample.x == pytest.approx((state.x - start.x) * 1.015, abs=0.01)
    assert abs(sample.y) < 0.01
    np.testing.assert_array_equal(with_odometry.capture().points, without.capture().points)
