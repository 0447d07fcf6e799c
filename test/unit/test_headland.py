"""The headland turn's state machine: each phase transition, the entry checks, the bounded
search and its limits, with the rover simulated as a perfect unicycle (no ROS, no sim)."""

from __future__ import annotations

import math

import pytest

from vineyard_nav.core.headland import (
    HeadlandPhase,
    HeadlandTurn,
    LaneObservation,
    TurnSide,
)
from vineyard_nav.core.pose import integrate_pose, wrap_angle
from vineyard_nav.supervision.supervisor_config import SupervisorConfig

DT = 0.05
CONFIG = SupervisorConfig(headland_turn_radius=0.35, headland_margin=0.3,
                          headland_depth_limit=2.5, canopy_width=0.45, turn_speed=0.25,
                          turn_angular_speed=0.4)


def turn(config: SupervisorConfig = CONFIG) -> HeadlandTurn:
    return config.headland_turn()


def step(machine: HeadlandTurn, steps: int = 1) -> list[tuple[float, float]]:
    """Apply the machine's commands to a perfect rover for a few steps."""
    commands = []
    for _ in range(steps):
        command = machine.command()
        commands.append((command.linear, command.angular))
        machine.advance(integrate_pose((0.0, 0.0, 0.0), command.linear, command.angular, DT))
    return commands


def run_until(machine: HeadlandTurn, phase: HeadlandPhase, limit: int = 4000) -> list:
    phases = [machine.phase]
    for _ in range(limit):
        if machine.phase is phase and not machine._moves:
            return phases
        step(machine)
        if machine.phase is not phases[-1]:
            phases.append(machine.phase)
    raise AssertionError(f"never reached {phase}: {phases}")


def lane_seen_from(machine: HeadlandTurn, lane_y: float) -> LaneObservation:
    """What the fitter sees from the machine's pose of a lane along -x at lateral lane_y."""
    _, y, theta = machine.pose
    heading = wrap_angle(math.pi - theta)
    # The lane centre line in the rover frame: lateral distance of the rover to it.
    offset = (lane_y - y) * math.cos(theta)
    return LaneObservation(True, heading, offset)


def test_a_turn_exits_past_the_row_end_pivots_crosses_and_pivots_into_the_next_lane():
    machine = turn()
    assert machine.phase is HeadlandPhase.IN_ROW and not machine.active
    machine.begin(TurnSide.LEFT, row_width=1.55, row_end_ahead=0.4)
    assert machine.phase is HeadlandPhase.EXITING
    phases = run_until(machine, HeadlandPhase.ENTERING)
    assert phases == [HeadlandPhase.EXITING, HeadlandPhase.TURNING, HeadlandPhase.CROSSING,
                      HeadlandPhase.TURNING, HeadlandPhase.ENTERING]
    x, y, theta = machine.pose
    assert x == pytest.approx(0.4 + 0.35 + 0.3, abs=0.03)  # row end + pivot circle + margin
    assert y == pytest.approx(1.55 + 0.45, abs=0.03)  # one lane pitch to the left
    assert abs(wrap_angle(theta - math.pi)) < math.radians(1.5)
    assert machine.report.depth_used == pytest.approx(0.65, abs=0.03)


def test_a_right_turn_that_skips_a_lane_crosses_two_pitches_to_the_right():
    machine = turn()
    machine.begin(TurnSide.RIGHT, row_width=1.05, row_end_ahead=-0.2, lanes=2)
    run_until(machine, HeadlandPhase.ENTERING)
    assert machine.pose[1] == pytest.approx(-2 * 1.5, abs=0.03)
    assert machine.report.cross_distance == pytest.approx(3.0)


def test_pivots_do_not_move_the_rover_and_straight_drives_respect_the_speeds():
    machine = turn()
    machine.begin(TurnSide.LEFT, 1.5, 0.0)
    while machine.phase is not HeadlandPhase.ENTERING:
        phase = machine.phase
        linear, angular = step(machine)[0]
        assert 0.0 <= linear <= CONFIG.turn_speed + 1e-9
        assert abs(angular) <= CONFIG.turn_angular_speed + 1e-9
        if phase is HeadlandPhase.TURNING and machine.phase is HeadlandPhase.TURNING:
            assert linear == 0.0


def test_the_exit_never_goes_past_the_depth_limit():
    config = SupervisorConfig(headland_turn_radius=1.5, headland_margin=1.0,
                              headland_depth_limit=1.2)
    machine = turn(config)
    machine.begin(TurnSide.LEFT, 1.5, 0.5)
    run_until(machine, HeadlandPhase.ENTERING)
    assert machine.report.depth_used <= 1.2 + 0.02


def test_already_past_the_exit_point_the_turn_pivots_at_once():
    machine = turn()
    machine.begin(TurnSide.LEFT, 1.5, -2.0)
    step(machine)
    assert machine.phase is HeadlandPhase.TURNING


def test_an_aligned_lane_hands_over_after_the_confirm_frames():
    machine = turn()
    machine.begin(TurnSide.LEFT, 1.55, 0.0)
    run_until(machine, HeadlandPhase.ENTERING)
    lane = 2.0
    for _ in range(machine.entry.settle_frames):  # frames taken while still pivoting
        machine.observe(LaneObservation(False))
    for index in range(machine.entry.confirm_frames):
        assert machine.phase is HeadlandPhase.ENTERING, index
        machine.observe(lane_seen_from(machine, lane))
    assert machine.phase is HeadlandPhase.IN_ROW and not machine.active


def test_a_skewed_or_offset_entry_is_squared_up_before_the_hand_over():
    machine = turn()
    machine.begin(TurnSide.LEFT, 1.55, 0.0)
    run_until(machine, HeadlandPhase.ENTERING)
    lane = 2.0 + 0.3  # the lane is 0.3 m further left than the odometry's crossing
    for _ in range(3000):
        if not machine.active:
            break
        if machine._moves:
            step(machine)
        else:
            machine.observe(lane_seen_from(machine, lane))
    assert machine.phase is HeadlandPhase.IN_ROW
    assert machine.pose[1] == pytest.approx(lane, abs=CONFIG.entry_offset + 0.02)
    assert abs(wrap_angle(machine.pose[2] - math.pi)) <= math.radians(
        CONFIG.entry_heading_deg + 0.5)


def test_a_missing_lane_is_searched_for_within_bounds_then_the_turn_fails():
    machine = turn()
    machine.begin(TurnSide.LEFT, 1.55, 0.0)
    run_until(machine, HeadlandPhase.ENTERING)
    start_x = machine.pose[0]
    sweep = math.radians(CONFIG.search_sweep_deg)
    for _ in range(20000):
        if machine.phase is HeadlandPhase.FAILED:
            break
        if machine._moves:
            step(machine)
        else:
            machine.observe(LaneObservation(False))
        assert abs(wrap_angle(machine.pose[2] - math.pi)) <= sweep + math.radians(1.5)
    assert machine.phase is HeadlandPhase.FAILED and not machine.active
    assert "not found" in machine.report.reason
    crept = start_x - machine.pose[0]
    assert crept <= CONFIG.search_distance + 0.02
    assert crept == pytest.approx(machine.report.search_crept, abs=0.03)
    assert machine.command().linear == 0.0 and machine.command().angular == 0.0


def test_a_fit_far_off_the_expected_lane_is_not_taken_for_it():
    machine = turn()
    machine.begin(TurnSide.LEFT, 1.55, 0.0)
    run_until(machine, HeadlandPhase.ENTERING)
    for _ in range(machine.entry.settle_frames + machine.entry.wait_frames - 1):
        machine.observe(LaneObservation(True, math.radians(60.0), 0.0))  # the headland edge
    assert machine.phase is HeadlandPhase.ENTERING and not machine._moves
    machine.observe(LaneObservation(True, 0.0, 2.0))  # a lane centre 2 m aside
    assert machine._moves  # the first search step


def test_the_neighbouring_lane_is_not_taken_for_the_expected_one():
    """Rows 1.35 m wide between canopies of 0.45 m: a 1.8 m pitch. The crossing came up
    0.7 m short, so the lane the rover left is 1.1 m aside, nearer than the 1.2 m capture
    offset but past half a pitch: it is the neighbour, not stepped into."""
    machine = turn()
    machine.begin(TurnSide.LEFT, 1.35, 0.0)
    run_until(machine, HeadlandPhase.ENTERING)
    crossed = machine.pose[1]
    left_lane = crossed - 1.1  # the lane left behind, seen 1.1 m to the rover's left
    for _ in range(400):
        if machine._moves:
            step(machine)
        else:
            machine.observe(lane_seen_from(machine, left_lane))
        assert machine.pose[1] > crossed - 0.3, "stepped toward the neighbouring lane"
    assert machine.phase in (HeadlandPhase.ENTERING, HeadlandPhase.FAILED)


def test_cancel_ends_any_phase_and_the_settings_are_validated():
    machine = turn()
    machine.begin(TurnSide.RIGHT, 1.5, 0.0)
    step(machine, 30)
    machine.cancel()
    assert machine.phase is HeadlandPhase.IN_ROW and machine.command().linear == 0.0
    with pytest.raises(ValueError):
        SupervisorConfig(rows_to_traverse=0).validate()
    with pytest.raises(ValueError):
        SupervisorConfig(first_turn="up").validate()
    with pytest.raises(ValueError):
        SupervisorConfig(row_skip=-1).validate()
