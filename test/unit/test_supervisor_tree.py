"""Each transition of the supervisor's behaviour tree, with its trigger, without ROS."""

import math

import pytest

from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.supervision.context import Mission, Source, SupervisorContext
from vineyard_nav.supervision.supervisor_config import SupervisorConfig
from vineyard_nav.supervision.tree import Supervisor


class Clock:
    """Drives the supervisor the way the node does: row status + commands at 15 Hz."""

    def __init__(self, supervisor: Supervisor) -> None:
        self.supervisor = supervisor
        self.now = 0.0

    def frame(self, status=RowStatus.OK, sources=(Source.NMPC,), dt=1 / 15, heading=0.0,
              evidence=5.0):
        """One camera frame; its borders (`heading` [rad] of the row on `evidence` metres,
        None for no two-sided fit) reach the supervisor before its commands."""
        self.now += dt
        context = self.supervisor.context
        context.note_row_status(status, self.now)
        context.note_row_heading(heading, evidence)
        for source in sources:
            context.note_command(source, 0.4, 0.0, self.now)
        decision, _ = self.supervisor.tick(self.now)
        return decision

    def silence(self, seconds: float):
        self.now += seconds
        return self.supervisor.tick(self.now)[0]


@pytest.fixture
def clock() -> Clock:
    supervisor = Supervisor(SupervisorContext())
    supervisor.context.start()
    return Clock(supervisor)


def test_idle_until_started_and_after_stop():
    supervisor = Supervisor(SupervisorContext())
    clock = Clock(supervisor)
    assert clock.frame().behaviour == "idle"
    supervisor.context.start()
    assert clock.frame().source is Source.NMPC
    supervisor.context.stop()
    decision = clock.frame()
    assert decision.behaviour == "idle" and decision.source is Source.NONE


def test_emergency_stop_latches_until_explicit_start(clock):
    clock.frame()
    clock.supervisor.context.emergency_stop = True
    for _ in range(5):
        assert clock.frame().behaviour == "emergency stop"
    clock.supervisor.context.start()
    assert clock.frame().source is Source.NMPC


def test_stale_row_estimate_stops_within_half_a_second_and_resumes(clock):
    assert clock.frame().source is Source.NMPC
    assert clock.silence(0.2).source is Source.NMPC
    decision = clock.silence(0.2)  # 0.4 s without a frame
    assert decision.behaviour == "no data" and decision.source is Source.NONE
    assert clock.frame().source is Source.NMPC


def test_stale_controller_command_holds(clock):
    clock.frame()
    decision = clock.frame(sources=())
    assert decision.source is Source.NMPC  # last command still fresh (67 ms)
    for _ in range(5):
        decision = clock.frame(sources=())
    assert decision.behaviour == "hold" and decision.source is Source.NONE


def test_near_perpendicular_hands_over_to_fallback_until_aligned(clock):
    clock.frame()
    sources = (Source.NMPC, Source.FALLBACK)
    perpendicular = RowStatus.NEAR_PERPENDICULAR
    assert clock.frame(perpendicular, sources).source is Source.NMPC  # not yet confirmed
    clock.frame(perpendicular, sources)
    assert clock.frame(perpendicular, sources).source is Source.FALLBACK
    # The row comes back but the fallback is not aligned yet: stay in recovery.
    for _ in range(5):
        assert clock.frame(RowStatus.OK, sources).source is Source.FALLBACK
    clock.supervisor.context.fallback_aligned = True
    decisions = [clock.frame(RowStatus.OK, sources).source for _ in range(4)]
    assert decisions[-1] is Source.NMPC


def test_a_row_far_off_the_heading_hands_over_to_fallback_until_aligned(clock):
    context = clock.supervisor.context
    sources = (Source.NMPC, Source.FALLBACK)
    thirty = math.radians(30.0)
    for _ in range(2):  # not yet confirmed: at the start, hold rather than drive across
        decision = clock.frame(RowStatus.OK, sources, heading=thirty)
        assert decision.source is Source.NONE and decision.behaviour == "recover alignment"
    decision = clock.frame(RowStatus.OK, sources, heading=thirty)
    assert decision.behaviour == "recover alignment" and decision.source is Source.FALLBACK
    context.fallback_aligned = True
    decisions = [clock.frame(RowStatus.OK, sources, heading=math.radians(2.0)).source
                 for _ in range(3)]
    assert decisions[-1] is Source.NMPC


def test_once_the_rover_has_moved_its_heading_is_the_nmpc_s_own(clock):
    context = clock.supervisor.context
    context.travelled = 0.5  # a narrow right-lane start turns 20+ degrees into its lane
    for _ in range(5):
        decision = clock.frame(RowStatus.OK, (Source.NMPC, Source.FALLBACK),
                               heading=math.radians(30.0))
        assert decision.source is Source.NMPC


def test_a_small_angle_is_no_misalignment(clock):
    for _ in range(10):
        decision = clock.frame(RowStatus.OK, (Source.NMPC, Source.FALLBACK),
                               heading=math.radians(12.0))
        assert decision.source is Source.NMPC


def test_at_the_start_a_command_waits_for_its_frame_s_heading(clock):
    """The NMPC's command can arrive before its frame's borders: nothing is forwarded until
    a frame has shown the row along the rover's heading."""
    context = clock.supervisor.context
    context.note_row_status(RowStatus.OK, 0.05)
    context.note_command(Source.NMPC, 0.4, 0.0, 0.05)
    decision, _ = clock.supervisor.tick(0.05)
    assert decision.source is Source.NONE and "heading" in decision.reason
    context.note_row_heading(math.radians(30.0), evidence=5.0)  # the borders, then: off
    assert clock.supervisor.tick(0.06)[0].source is Source.NONE
    # An aligned frame, on the other hand, releases its command at once ...
    clock.supervisor.context.start()
    context.note_row_heading(math.radians(3.0), evidence=5.0)
    assert clock.supervisor.tick(0.07)[0].source is Source.NMPC
    # ... and once checked, a later frame's command goes out before its borders arrive.
    context.note_command(Source.NMPC, 0.4, 0.0, 0.1)
    context.note_row_status(RowStatus.OK, 0.1)
    assert clock.supervisor.tick(0.1)[0].source is Source.NMPC


@pytest.mark.parametrize("angle_deg, evidence", [(30.0, 0.8), (None, 5.0)])
def test_a_short_fit_or_no_fit_waits_for_a_check_then_drives(clock, angle_deg, evidence):
    """No trusted heading at the start: hold recovery_heading_wait, then trust the NMPC."""
    angle = None if angle_deg is None else math.radians(angle_deg)
    sources = (Source.NMPC, Source.FALLBACK)
    wait = clock.supervisor.context.config.recovery_heading_wait
    decisions = [clock.frame(RowStatus.OK, sources, heading=angle, evidence=evidence)
                 for _ in range(30)]
    held = [decision.source is Source.NONE for decision in decisions]
    first_drive = held.index(False)
    assert all(held[:first_drive]) and not any(held[first_drive:]), held
    assert first_drive * (1 / 15) == pytest.approx(wait, abs=1 / 15 + 1e-9)
    assert all(decision.source is Source.NMPC for decision in decisions[first_drive:])


def test_a_rover_already_moving_does_not_wait_for_a_heading_check(clock):
    clock.supervisor.context.travelled = 0.5  # the check is for a start at rest only
    for _ in range(3):
        assert clock.frame(heading=None).source is Source.NMPC


def test_lost_row_triggers_recovery(clock):
    for _ in range(3):
        decision = clock.frame(RowStatus.NO_ROW, (Source.NMPC, Source.FALLBACK))
    assert decision.behaviour == "recover alignment"


def test_lost_view_after_travel_coasts_then_completes_the_row(clock):
    context = clock.supervisor.context
    for _ in range(20):  # an empty view at the start is no row end: hold, never coast
        assert clock.frame(RowStatus.EMPTY_VIEW).source is not Source.COAST
    context.travelled = 10.0
    clock.frame(RowStatus.OK)
    decision = clock.frame(RowStatus.EMPTY_VIEW)
    assert decision.behaviour == "exit row" and decision.source is Source.COAST
    context.travelled += 0.5
    assert clock.frame(RowStatus.OK).source is Source.NMPC  # a gap: the row came back
    decision = clock.frame(RowStatus.NO_ROW)
    assert decision.source is Source.COAST
    context.travelled += context.config.exit_distance
    assert clock.frame(RowStatus.NO_ROW).behaviour == "mission complete"
    assert clock.frame(RowStatus.OK).behaviour == "mission complete"  # latched
    context.start()
    assert clock.frame(RowStatus.OK).source is Source.NMPC


def test_near_perpendicular_after_travel_recovers_only_when_misaligned(clock):
    context = clock.supervisor.context
    context.travelled = 10.0
    context.fallback_aligned = True  # the end posts across the headland, rover still aligned
    decision = clock.frame(RowStatus.NEAR_PERPENDICULAR, (Source.NMPC, Source.FALLBACK))
    assert decision.source is Source.COAST
    context.fallback_aligned = False  # the rover really turned away from the row
    for _ in range(3):
        decision = clock.frame(RowStatus.NEAR_PERPENDICULAR, (Source.NMPC, Source.FALLBACK))
    assert decision.source is Source.FALLBACK


@pytest.mark.parametrize(("heading_deg", "travel_since", "expected"), [
    (4.0, 1.0, Source.COAST),  # just outside the fallback's 3 degrees: still the headland
    # The last trusted fit had the row far off the heading, 1 m back: the coast pivots
    # back onto that direction (supervision.coast) rather than the fallback aligning the
    # rover with the view across the row.
    (30.0, 1.0, Source.COAST),
    (4.0, 3.0, Source.FALLBACK),  # that fit is too far back to vouch for the heading
])
def test_near_perpendicular_at_a_row_end_is_the_headland_while_facing_the_row(
        clock, heading_deg, travel_since, expected):
    context = clock.supervisor.context
    context.travelled = 10.0
    sources = (Source.NMPC, Source.FALLBACK)
    clock.frame(RowStatus.OK, sources, heading=math.radians(heading_deg))
    context.travelled += travel_since
    assert not context.fallback_aligned
    for _ in range(3):
        decision = clock.frame(RowStatus.NEAR_PERPENDICULAR, sources, heading=None,
                               evidence=0.0)
    assert decision.source is expected


def test_a_new_start_forgets_the_last_missions_trusted_heading(clock):
    context = clock.supervisor.context
    context.travelled = 20.0
    clock.frame(RowStatus.OK, heading=0.0)
    context.start()  # travelled back to 0: the old fit would otherwise seem 20 m ahead
    context.travelled = 10.0
    assert not context.facing_row()


def test_target_approach_only_in_approach_mission(clock):
    context = clock.supervisor.context
    context.approach_state, context.approach_state_time = "approaching", clock.now + 1 / 15
    both = (Source.NMPC, Source.APPROACH)
    assert clock.frame(sources=both).source is Source.NMPC
    context.mission = Mission.TRAVERSE_AND_APPROACH
    context.approach_state_time = clock.now + 1 / 15
    assert clock.frame(sources=both).source is Source.APPROACH
    context.approach_state = "done"
    assert clock.frame(sources=both).source is Source.NMPC


def test_transition_flag_reports_changes_once(clock):
    clock.supervisor.tick(clock.now)
    _, changed = clock.supervisor.tick(clock.now)
    assert not changed


def test_config_validation():
    with pytest.raises(ValueError, match="input_timeout"):
        SupervisorConfig(input_timeout=0.0).validate()
    with pytest.raises(ValueError, match="exit_speed"):
        SupervisorConfig(exit_speed=-0.1).validate()


def test_wide_row_coasts_its_width_plus_a_margin(clock):
    """In a 2.5 m row the last plants leave the view about 1 m before the row end."""
    from vineyard_nav.core.geometry import Lane, Line

    context = clock.supervisor.context
    context.note_row_width(Lane(Line(0.0, 1.0), Line(0.0, -1.0)))
    assert context.exit_distance() == pytest.approx(2.0 + context.config.exit_beyond_width)
    context.travelled = 10.0
    clock.frame(RowStatus.OK)
    assert clock.frame(RowStatus.EMPTY_VIEW).source is Source.COAST
    context.travelled += context.config.exit_distance + 0.1  # the narrow-row distance
    assert clock.frame(RowStatus.EMPTY_VIEW).source is Source.COAST
    context.travelled += context.exit_distance()
    assert clock.frame(RowStatus.EMPTY_VIEW).behaviour == "mission complete"


def test_a_wide_rows_coast_keeps_its_width_when_the_last_fits_read_narrow(clock):
    """The last fits before a 4 m row's end see its thinning end plants only."""
    from vineyard_nav.core.geometry import Lane, Line

    context = clock.supervisor.context
    for _ in range(5):
        context.note_row_width(Lane(Line(0.0, 1.8), Line(0.0, -1.8)))
    context.note_row_width(Lane(Line(0.0, 1.1), Line(0.0, -1.1)))
    assert context.exit_distance() == pytest.approx(3.6 + context.config.exit_beyond_width)


def test_without_a_row_width_the_configured_exit_distance_is_used(clock):
    from vineyard_nav.core.geometry import Lane, Line

    context = clock.supervisor.context
    assert context.exit_distance() == context.config.exit_distance
    context.note_row_width(Lane(Line(0.0, 0.05), Line(0.0, -0.05)))  # implausible: ignored
    assert context.row_width is None
    assert context.exit_distance() == context.config.exit_distance


def test_a_blind_sensor_holds_instead_of_coasting_and_resumes_when_it_sees(clock):
    """After real travel an empty view is a row end (coast); a blind one is a fault: zero
    at once, for as long as it lasts, then the NMPC again without a start call."""
    clock.supervisor.context.travelled = 5.0
    for _ in range(3):
        clock.frame()
    decision = clock.frame(RowStatus.BLIND, sources=(Source.NMPC, Source.FALLBACK))
    assert decision.behaviour == "sensor blind" and decision.source is Source.NONE
    for _ in range(45):  # 3 s blind
        decision = clock.frame(RowStatus.BLIND, sources=(Source.NMPC, Source.FALLBACK))
        assert decision.source is Source.NONE
    assert not clock.supervisor.context.mission_complete
    assert clock.frame().source is Source.NMPC
    assert clock.frame(RowStatus.EMPTY_VIEW).source is Source.COAST


def test_a_ragged_row_ends_short_wrong_fit_does_not_turn_the_headland_into_a_recovery(clock):
    """The last plants of a ragged row end fit, on 1.7 m, a row 47 deg to the left: a row
    cannot turn so within a metre, so the rover still faces along the row it followed and
    the end posts across the view are the headland: it coasts out, no fallback pivot."""
    context = clock.supervisor.context
    context.travelled = 10.0
    sources = (Source.NMPC, Source.FALLBACK)
    clock.frame(RowStatus.OK, sources, heading=0.0, evidence=5.0)
    context.travelled += 0.1
    clock.frame(RowStatus.ONE_SIDE_MISSING, sources, heading=math.radians(47.0), evidence=1.7)
    assert context.facing_row()
    for _ in range(4):
        decision = clock.frame(RowStatus.NEAR_PERPENDICULAR, sources, heading=None,
                               evidence=0.0)
    assert decision.source is Source.COAST


def test_a_short_fit_along_the_row_after_the_rover_turned_is_trusted(clock):
    """The rover turned 30 deg left since the last trusted fit (odometry): the row now lies
    30 deg to its right, and a short fit showing that is the row, not a jump."""
    context = clock.supervisor.context
    context.travelled = 10.0
    clock.frame(RowStatus.OK, heading=0.0, evidence=5.0)
    context.note_motion((0.0, 0.0, math.radians(30.0)))
    clock.frame(RowStatus.OK, heading=math.radians(-30.0), evidence=1.7)
    assert context.trusted_heading == pytest.approx(math.radians(-30.0))
