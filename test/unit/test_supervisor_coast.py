"""The coast out of a row holds the tracked row's direction: a rover the NMPC turned toward a
gap at a ragged row end pivots back onto the row before it coasts, or stops."""

import math

import pytest

from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.core.pose import integrate_pose
from vineyard_nav.core.row_consistency import DEFAULT_LIMITS
from vineyard_nav.supervision.coast import (
    CoastState,
    aligned_band,
    coast_command,
    coast_heading_limit,
)
from vineyard_nav.supervision.context import Source, SupervisorContext
from vineyard_nav.supervision.tree import Supervisor

DT = 1 / 15


class Rover:
    """The supervisor, the forwarded command integrated into its travel and turn, as the
    node and the lock-step loop chain them."""

    def __init__(self) -> None:
        self.supervisor = Supervisor(SupervisorContext())
        self.context = self.supervisor.context
        self.context.start()
        self.now = 0.0
        self.command = (0.0, 0.0)

    def frame(self, status, heading=None, evidence=0.0, nmpc=(0.4, 0.0)):
        self.now += DT
        context = self.context
        context.note_row_status(status, self.now)
        context.note_row_heading(heading, evidence)
        context.note_command(Source.NMPC, *nmpc, self.now)
        decision, _ = self.supervisor.tick(self.now)
        fresh = (context.fresh_command(decision.source)
                 if decision.source is not Source.NONE else None)
        self.command = (fresh.linear, fresh.angular) if fresh is not None else (0.0, 0.0)
        context.travelled += max(self.command[0], 0.0) * DT
        context.note_motion(integrate_pose((0.0, 0.0, 0.0), *self.command, DT))
        return decision

    def along_the_row(self, metres: float) -> None:
        while self.context.travelled < metres:
            self.frame(RowStatus.OK, heading=0.0, evidence=5.0)

    def turn(self, degrees: float) -> None:
        """The NMPC's spin toward a gap on the last short fits (none of them trusted)."""
        self.context.note_motion((0.0, 0.0, math.radians(degrees)))


def test_a_coast_that_starts_aligned_drives_along_the_tracked_row():
    rover = Rover()
    rover.along_the_row(10.0)
    decision = rover.frame(RowStatus.EMPTY_VIEW)
    assert decision.behaviour == "exit row" and decision.source is Source.COAST
    assert rover.command == pytest.approx((rover.context.config.exit_speed, 0.0))


def test_a_coast_misaligned_by_the_nmpc_pivots_back_onto_the_row_first():
    """The NMPC turned the rover 40 deg right toward a gap; the view goes empty. The old
    coast drove straight on, into the canopy beyond the gap; this one turns on the spot back
    onto the row, then coasts along it."""
    rover = Rover()
    rover.along_the_row(10.0)
    rover.turn(-40.0)
    start = rover.context.travelled
    decision = rover.frame(RowStatus.EMPTY_VIEW)
    assert decision.behaviour == "exit row" and decision.source is Source.COAST
    assert decision.reason == "row end: heading 40 deg off the tracked row, re-aligning"
    assert rover.command[0] == 0.0 and rover.command[1] > 0.0  # left, back onto the row
    reasons = set()
    for _ in range(60):
        decision = rover.frame(RowStatus.EMPTY_VIEW)
        reasons.add(decision.reason)
        if rover.command[0] > 0.0:
            break
    assert rover.command[0] > 0.0, "never coasted after re-aligning"
    # Nothing coasted while off the row, only the one frame since the pivot ended.
    assert rover.context.travelled == pytest.approx(
        start + rover.context.config.exit_speed * DT)
    assert abs(rover.context.tracked_row_angle()) <= aligned_band(DEFAULT_LIMITS) + 0.05
    assert len(reasons - {decision.reason}) == 1  # one log line for the whole pivot
    for _ in range(40):  # then straight on, along the row
        rover.frame(RowStatus.EMPTY_VIEW)
        assert rover.command == (rover.context.config.exit_speed, 0.0)


def test_a_misaligned_rover_with_only_an_old_tracked_direction_stops():
    """Past the tracker's hold distance of dead reckoning the row's direction is a guess:
    a rover off it stops rather than pivot onto it and coast blind."""
    rover = Rover()
    rover.along_the_row(10.0)
    for _ in range(90):  # 6 s on one-sided fits with no trusted direction: 2.4 m
        rover.frame(RowStatus.ONE_SIDE_MISSING, heading=None)
    assert rover.context.since_trusted_fit() > DEFAULT_LIMITS.hold_distance
    rover.turn(-60.0)
    decision = rover.frame(RowStatus.EMPTY_VIEW)
    assert decision.behaviour == "exit row" and decision.source is Source.NONE
    assert decision.reason.startswith("row end: heading 60 deg off the tracked row")
    assert decision.reason.endswith("stopping")
    assert rover.command == (0.0, 0.0)


def test_a_drift_a_new_fit_could_show_coasts_straight():
    """Within a fit's wobble plus the row's bend over the fit and since, the rover may still
    face along the row (a curve, a wobbly last fit): the coast goes straight, as before."""
    rover = Rover()
    rover.along_the_row(10.0)
    rover.turn(-15.0)
    decision = rover.frame(RowStatus.NO_ROW)
    assert decision.source is Source.COAST
    assert rover.command == (rover.context.config.exit_speed, 0.0)


@pytest.mark.parametrize("tracked_deg", [-60.0, -35.0, 35.0, 60.0])
def test_coast_command_never_drives_off_the_tracked_row(tracked_deg):
    tracked = math.radians(tracked_deg)
    command = coast_command(tracked, 0.5, 1.5, False, DEFAULT_LIMITS, 0.3, 0.4)
    assert command.state is CoastState.REALIGNING and command.linear == 0.0
    assert math.copysign(1.0, command.angular) == math.copysign(1.0, tracked)
    assert abs(command.angular) <= 0.4
    old = coast_command(tracked, 3.0, 1.5, False, DEFAULT_LIMITS, 0.3, 0.4)
    if abs(tracked) > coast_heading_limit(DEFAULT_LIMITS, 3.0, 1.5):  # no row bends so
        assert old.state is CoastState.STOPPED and (old.linear, old.angular) == (0.0, 0.0)
    else:
        assert old.state is CoastState.COASTING


def test_the_limit_is_the_trackers_consistency_limit():
    """A fit's wobble plus the row's largest bend over the metres since the trusted fit and
    the stretch it rested on (capped where the gate stops gating)."""
    limits = DEFAULT_LIMITS
    assert coast_heading_limit(limits, 0.0, 0.0) == pytest.approx(limits.heading_wobble)
    assert coast_heading_limit(limits, 1.0, 1.5) == pytest.approx(
        limits.heading_wobble + 2.5 * limits.max_curvature)
    assert coast_heading_limit(limits, 0.0, 10.0) == pytest.approx(
        coast_heading_limit(limits, 0.0, limits.short_evidence))
    within = coast_command(0.9 * limits.heading_wobble, 0.0, 0.0, False, limits, 0.3, 0.4)
    assert (within.state, within.linear, within.angular) == (CoastState.COASTING, 0.3, 0.0)
    nothing = coast_command(None, 0.0, 0.0, False, limits, 0.3, 0.4)
    assert (nothing.state, nothing.linear, nothing.angular) == (CoastState.COASTING, 0.3, 0.0)


def test_the_supervisor_declares_the_trackers_hold_distance_it_stops_on():
    """One lane_tracking_consistency_hold_distance in the robot config's /** must reach the
    supervisor's coast as it reaches the NMPC's tracker."""
    from vineyard_nav.parameters import ROW_CONSISTENCY, ROW_END_HOLD, consistency_limits

    names = {spec.name for spec in (*ROW_CONSISTENCY, *ROW_END_HOLD)}
    assert "lane_tracking_consistency_hold_distance" in names
    limits = consistency_limits({"lane_tracking_consistency_hold_distance": 3.5})
    assert limits.hold_distance == 3.5
    assert coast_command(math.radians(50.0), 3.0, 1.5, False, limits, 0.3, 0.4).state is (
        CoastState.REALIGNING)


@pytest.mark.parametrize("status", [RowStatus.ONE_SIDE_MISSING, RowStatus.OK])
def test_a_pivot_back_onto_the_row_goes_on_through_untrusted_fits(status):
    """The ragged row end's short fits that turned the rover keep flickering in during the
    pivot: the NMPC gets the rover back only once it faces along the row."""
    rover = Rover()
    rover.along_the_row(10.0)
    rover.turn(-50.0)
    assert rover.frame(RowStatus.EMPTY_VIEW).reason.endswith("re-aligning")
    for _ in range(3):
        decision = rover.frame(status, heading=None, nmpc=(0.4, -0.3))
        assert decision.source is Source.COAST and rover.command[0] == 0.0
        assert rover.command[1] > 0.0
    for _ in range(60):
        decision = rover.frame(status, heading=None, nmpc=(0.4, -0.3))
        if decision.source is Source.NMPC:
            break
    assert decision.source is Source.NMPC
    assert abs(rover.context.tracked_row_angle()) <= aligned_band(DEFAULT_LIMITS) + 0.05


def test_a_near_perpendicular_view_after_real_travel_turned_off_the_row_pivots_back():
    """At a ragged row end the rover, turned 35 deg off the row, sees the next row's ends
    across the view (near_perpendicular). The fallback would align it with that and hand it
    back to the NMPC on a short fit, which turned it away again (a DDS run cycled so for
    100 s one metre short of its goal): the coast pivots back onto the tracked row, then
    coasts out along it."""
    rover = Rover()
    rover.along_the_row(10.0)
    rover.turn(-35.0)
    decision = rover.frame(RowStatus.NEAR_PERPENDICULAR)
    assert decision.behaviour == "exit row" and decision.source is Source.COAST
    assert rover.command[0] == 0.0 and rover.command[1] > 0.0
    behaviours = set()
    for _ in range(80):
        behaviours.add(rover.frame(RowStatus.NEAR_PERPENDICULAR).behaviour)
    assert behaviours == {"exit row"}
    assert not rover.context.recovering
    assert rover.command == (rover.context.config.exit_speed, 0.0)
    assert abs(rover.context.tracked_row_angle()) <= aligned_band(DEFAULT_LIMITS) + 0.05


def test_near_perpendicular_with_only_an_old_tracked_direction_is_still_the_fallbacks():
    """Past the hold distance there is no direction to pivot onto: the view across the row
    is a misalignment for the fallback, as before."""
    rover = Rover()
    rover.along_the_row(10.0)
    for _ in range(90):
        rover.frame(RowStatus.ONE_SIDE_MISSING, heading=None)
    assert rover.context.since_trusted_fit() > DEFAULT_LIMITS.hold_distance
    rover.turn(-35.0)
    for _ in range(5):
        decision = rover.frame(RowStatus.NEAR_PERPENDICULAR)
    assert decision.behaviour == "recover alignment"


def test_a_coast_through_a_view_across_the_row_runs_to_the_row_end_past_the_hold_distance():
    """The last fits at a ragged row end put the row 22 deg off (not facing it), and the
    view goes near-perpendicular. The coast that starts on the tracked direction goes on
    to the row end even once that direction is older than the hold distance: handing the
    rover to the fallback there aligned it with the headland and started the coast over,
    so a four-row serpentine drove toward the headland fence."""
    rover = Rover()
    context = rover.context
    context.row_width, context.row_widths = 1.5, [1.5]
    rover.along_the_row(10.0)
    rover.frame(RowStatus.OK, heading=math.radians(22.0), evidence=5.0)
    assert not context.facing_row()
    assert context.exit_distance() > DEFAULT_LIMITS.hold_distance
    behaviours = []
    for _ in range(400):
        decision = rover.frame(RowStatus.NEAR_PERPENDICULAR)
        behaviours.append(decision.behaviour)
        if context.mission_complete:
            break
    assert context.mission_complete
    assert set(behaviours[:-1]) == {"exit row"} and not context.recovering
    assert context.since_trusted_fit() > DEFAULT_LIMITS.hold_distance
