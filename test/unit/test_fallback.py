"""The realignment P-controller: convergence, saturation, hysteresis, dead reckoning."""

from __future__ import annotations

import math

import pytest

from vineyard_nav.core.fallback import FallbackConfig, FallbackController
from vineyard_nav.core.geometry import Line

DT = 0.1


def realign(controller: FallbackController, error: float, steps: int = 200):
    """Turn a simulated rover with the commands; return (true error, commands) at alignment."""
    controller.set_heading_error(error)
    true_error = error
    commands = []
    for index in range(steps):
        command = controller.step(elapsed=DT if index else 0.0)
        commands.append(command)
        if command.aligned:
            return true_error, commands
        true_error -= command.angular * DT
    raise AssertionError(f"not aligned after {steps} steps, error {math.degrees(true_error)}")


@pytest.mark.parametrize("degrees", [30.0, 80.0, -80.0, 179.0])
def test_converges_to_aligned(degrees):
    config = FallbackConfig()
    controller = FallbackController(config)
    true_error, commands = realign(controller, math.radians(degrees))
    assert abs(true_error) <= config.aligned_tolerance + 1e-9
    assert controller.heading_error == pytest.approx(true_error, abs=1e-9)
    assert all(command.linear == 0.0 for command in commands)
    # Turned toward the row the short way, never overshooting past the tolerance band.
    signs = {math.copysign(1.0, command.angular) for command in commands if command.angular}
    assert signs == {math.copysign(1.0, degrees)}


def test_angular_velocity_saturates():
    config = FallbackConfig(gain=1.0, angular_velocity_max=0.5)
    controller = FallbackController(config)
    controller.set_heading_error(math.radians(80.0))
    assert controller.step().angular == pytest.approx(0.5)
    controller.set_heading_error(math.radians(-80.0))
    assert controller.step().angular == pytest.approx(-0.5)
    controller.set_heading_error(0.2)
    assert controller.step().angular == pytest.approx(0.2)


def test_aligned_needs_a_hold_and_has_hysteresis():
    config = FallbackConfig(
        aligned_tolerance=math.radians(3.0), release_tolerance=math.radians(6.0), hold_steps=3
    )
    controller = FallbackController(config)
    flags = []
    for degrees in (2.0, 2.0, 2.0, 4.5, 5.5, 7.0, 2.0):
        controller.set_heading_error(math.radians(degrees))
        flags.append(controller.step().aligned)
    # Held 3 steps -> aligned; 4.5 and 5.5 deg stay aligned (within release); 7 deg releases;
    # one step back within tolerance is not enough to be aligned again.
    assert flags == [False, False, True, True, True, False, False]


def test_an_interruption_of_the_hold_restarts_it():
    controller = FallbackController(FallbackConfig(hold_steps=3))
    flags = []
    for degrees in (1.0, 1.0, 5.0, 1.0, 1.0, 1.0):
        controller.set_heading_error(math.radians(degrees))
        flags.append(controller.step().aligned)
    assert flags == [False, False, False, False, False, True]


def test_without_a_trusted_row_it_stops():
    command = FallbackController().step(elapsed=DT)
    assert command.command == (0.0, 0.0)
    assert not command.has_direction and not command.aligned


def test_row_line_and_other_controllers_commands_update_the_error():
    controller = FallbackController()
    controller.set_row_line(Line(math.tan(math.radians(20.0)), 0.4))
    assert controller.heading_error == pytest.approx(math.radians(20.0))
    # The NMPC drove on turning left at 0.5 rad/s for 1 s after the last trusted fit.
    for _ in range(10):
        controller.advance(0.5, DT)
    assert controller.heading_error == pytest.approx(math.radians(20.0) - 0.5)
    controller.set_row_line(Line(float("nan"), 0.0))
    assert controller.heading_error == pytest.approx(math.radians(20.0) - 0.5)


def test_error_wraps_around_a_half_turn():
    controller = FallbackController()
    controller.set_heading_error(math.radians(170.0))
    controller.advance(-1.0, math.radians(20.0))
    assert controller.heading_error == pytest.approx(math.radians(-170.0))


def test_creeps_forward_only_when_nearly_aligned():
    config = FallbackConfig(creep_velocity=0.1, creep_error_max=math.radians(10.0))
    controller = FallbackController(config)
    controller.set_heading_error(math.radians(30.0))
    assert controller.step().linear == 0.0
    controller.set_heading_error(math.radians(5.0))
    assert controller.step().linear == pytest.approx(0.1)


@pytest.mark.parametrize(
    "change",
    [
        {"gain": 0.0},
        {"angular_velocity_max": -1.0},
        {"creep_velocity": -0.1},
        {"aligned_tolerance": 0.1, "release_tolerance": 0.05},
        {"hold_steps": 0},
        {"gain": float("inf")},
    ],
)
def test_validate_rejects_bad_settings(change):
    with pytest.raises(ValueError):
        FallbackConfig(**change).validate()


def degrees_line(degrees: float) -> Line:
    return Line(math.tan(math.radians(degrees)), 0.0)


def test_a_short_fit_through_a_gap_does_not_turn_the_rover():
    """At a ragged row end a one-sided fit on 1.85 m of plants ran 60 deg off, a line through
    the gap to the next row; realigning to it turned the rover into the row."""
    controller = FallbackController()
    assert controller.set_row_line(degrees_line(-3.0), 4.0)
    controller.advance(0.0, 1.0, 0.4)
    assert not controller.set_row_line(degrees_line(-60.0), 1.85)
    assert controller.heading_error == pytest.approx(math.radians(-3.0))
    assert controller.refused == 1
    command = controller.step()
    assert abs(command.angular) == pytest.approx(math.radians(3.0))


def test_the_same_direction_on_enough_row_counts():
    controller = FallbackController()
    controller.set_row_line(degrees_line(-3.0), 4.0)
    assert controller.set_row_line(degrees_line(-60.0), 3.5)
    assert controller.heading_error == pytest.approx(math.radians(-60.0))


def test_a_short_fit_the_row_can_turn_to_is_followed():
    controller = FallbackController()
    controller.set_row_line(degrees_line(0.0), 4.0)
    assert controller.set_row_line(degrees_line(-6.0), 1.8)
    assert controller.heading_error == pytest.approx(math.radians(-6.0))


def test_the_distance_driven_widens_the_bend_a_short_fit_may_show():
    # 30 deg on a 2 m fit: beyond 8 deg + 0.125 / m * 2 m just after the trust, within it
    # after 4 m more of row, over which the row may have bent that far.
    fresh, driven = FallbackController(), FallbackController()
    for controller in (fresh, driven):
        controller.set_row_line(degrees_line(0.0), 4.0)
    for _ in range(100):
        driven.advance(0.0, DT, 0.4)
    assert driven.travelled == pytest.approx(4.0)
    assert not fresh.set_row_line(degrees_line(30.0), 2.0)
    assert driven.set_row_line(degrees_line(30.0), 2.0)


def test_the_check_compares_with_the_dead_reckoned_direction():
    # Turned left 40 deg on the spot since the trusted fit: the row now lies 40 deg right.
    controller = FallbackController()
    controller.set_row_line(degrees_line(0.0), 4.0)
    for _ in range(14):
        controller.advance(0.5, DT)
    assert controller.set_row_line(degrees_line(-40.0), 1.8)
    controller.set_row_line(degrees_line(0.0), 4.0)
    for _ in range(14):
        controller.advance(0.5, DT)
    assert not controller.set_row_line(degrees_line(0.0), 1.8)


def test_a_near_perpendicular_seed_is_replaced_by_the_first_trusted_fit():
    """A rover started across the row turns toward a guess; the first fit on the row, even
    a short one far from the guess, is the row."""
    controller = FallbackController()
    controller.seed_row_line(degrees_line(80.0))
    assert controller.heading_error == pytest.approx(math.radians(80.0))
    controller.seed_row_line(degrees_line(-80.0))  # only a first direction is a seed
    assert controller.heading_error == pytest.approx(math.radians(80.0))
    assert controller.set_row_line(degrees_line(20.0), 1.6)
    assert not controller.set_row_line(degrees_line(-50.0), 1.6)
    assert controller.heading_error == pytest.approx(math.radians(20.0))


def test_a_reset_forgets_the_trusted_direction():
    controller = FallbackController()
    controller.set_row_line(degrees_line(0.0), 4.0)
    controller.reset()
    assert controller.set_row_line(degrees_line(-60.0), 1.6)
