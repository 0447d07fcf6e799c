"""After an obstacle stop the rover waits for the way, it does not steer around what stopped
it (core.obstacle_hold through the forwarder)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vineyard_nav.core.collision_guard import (
    CollisionGuard,
    CollisionGuardConfig,
    GuardDecision,
    GuardState,
    GuardView,
)
from vineyard_nav.core.nmpc_config import VelocityLimits
from vineyard_nav.core.obstacle_hold import ObstacleHold
from vineyard_nav.core.visibility import ViewCheck
from vineyard_nav.supervision.forwarding import CommandForwarder

LIMITS = VelocityLimits(0.0, 1.0, 0.5)
WORKER = np.array([[0.28, -0.05], [0.28, 0.05], [0.30, 0.0]])  # within the stop margin
STANDING = WORKER + np.array([0.17, 0.0])  # a step back: 0.2 m before the bumper


def view(points_xy: np.ndarray, stamp: float) -> GuardView:
    points = np.column_stack([points_xy, np.full(len(points_xy), 0.3)])
    return GuardView(stamp, points, ViewCheck.clear())


def drive(forwarder: CommandForwarder, points_xy: np.ndarray, now: float,
          linear: float = 0.3, angular: float = 0.0):
    forwarder.guard.view = view(points_xy, now)
    return forwarder.forward(linear, angular, now)


def test_a_rover_stopped_for_a_worker_neither_turns_nor_creeps_until_the_way_is_free():
    forwarder = CommandForwarder(LIMITS, CollisionGuard(CollisionGuardConfig()),
                                 resume_delay=1.0)
    assert drive(forwarder, np.zeros((0, 2)), 0.0).linear == pytest.approx(0.3)
    stopped = drive(forwarder, WORKER, 0.1)
    assert stopped.linear == 0.0 and stopped.guard.state is GuardState.STOPPED
    # The worker stands there: a turn on the spot away from them, and a slow arc past them
    # that the guard alone would let through, are both held.
    for step, (linear, angular) in enumerate([(0.0, 0.5), (0.0, -0.5), (0.05, 0.5)] * 3):
        sent = drive(forwarder, STANDING, 0.2 + 0.1 * step, linear, angular)
        assert (sent.linear, sent.angular) == (0.0, 0.0), (linear, angular)
    alone = forwarder.guard.limit(0.05, 0.5, 1.0)
    assert (alone.linear, alone.angular) == (0.05, 0.5)  # what the guard alone lets through
    # The worker has left: still held for resume_delay, then the rover drives again.
    left = 2.0
    for step in range(10):
        sent = drive(forwarder, np.zeros((0, 2)), left + 0.1 * step)
        assert sent.linear == 0.0, step
    assert drive(forwarder, np.zeros((0, 2)), left + 1.05).linear == pytest.approx(0.3)
    assert forwarder.hold.holds == 1


def test_the_hold_ends_only_when_the_way_straight_ahead_is_free_beyond_the_stop_zone():
    config = CollisionGuardConfig()
    release = config.stopping_distance(1.0) + config.stop_margin
    forwarder = CommandForwarder(LIMITS, CollisionGuard(config), resume_delay=0.5)
    drive(forwarder, WORKER, 0.0)
    # A crate further ahead but still within the stop zone at top speed keeps the hold.
    crate = np.array([[config.footprint_front + release - 0.1, 0.0]] * 3)
    for step in range(20):
        assert drive(forwarder, crate, 0.1 + 0.1 * step, 0.0, 0.3).angular == 0.0
    beyond = np.array([[config.footprint_front + release + 0.2, 0.0]] * 3)
    for step in range(5):
        drive(forwarder, beyond, 3.0 + 0.1 * step)
    assert drive(forwarder, beyond, 3.55).linear > 0.0


def test_a_blind_view_is_no_free_way_and_a_new_mission_starts_unheld():
    hold = ObstacleHold(release_distance=0.5, resume_delay=0.0)
    stopped = GuardDecision(0.0, 0.0, GuardState.STOPPED, ahead=0.2)
    assert hold.update(0.4, stopped, 0.0)
    blind = dataclasses.replace(stopped, state=GuardState.BLIND, ahead=float("inf"))
    assert hold.update(0.4, blind, 1.0)  # a sensor that cannot see never ends it
    hold.reset()
    assert not hold.update(0.4, GuardDecision(0.4, 0.0, GuardState.CLEAR), 2.0)
    # Standing facing something it never drove at (a start across the row) is no hold:
    # the rover may turn away.
    hold.reset()
    facing = GuardDecision(0.0, 0.4, GuardState.CLEAR, ahead=0.3)
    assert not any(hold.update(0.0, facing, 3.0 + 0.1 * k) for k in range(5))
    # Coming to a stop before something is one (the planner braked for it), though the
    # guard never stopped a command.
    assert not hold.update(0.3, GuardDecision(0.3, 0.0, GuardState.CLEAR, ahead=0.6), 4.0)
    assert hold.update(0.0, GuardDecision(0.0, 0.0, GuardState.CLEAR, ahead=0.3), 4.1)


@pytest.mark.parametrize("release, delay", [(float("nan"), 1.0), (-0.1, 1.0), (0.5, -1.0),
                                            (0.5, float("inf"))])
def test_bad_hold_settings_are_refused(release, delay):
    with pytest.raises(ValueError):
        ObstacleHold(release, delay)
