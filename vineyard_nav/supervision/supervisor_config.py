"""When the supervisor stops, recovers, coasts out of the row and turns in the headland.

The supervisor's parameters as one frozen, validated dataclass: the node declares them from
its fields, the lock-step loop and the tests build it directly, and the context reads it. It
stands apart from the supervisor's changing state (supervision.context) so the parameter
tables and the start-up check read a schema, not the state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vineyard_nav.core.headland import EntryLimits, HeadlandGeometry, HeadlandTurn
from vineyard_nav.parameters import check_settings, setting


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """When the supervisor stops, recovers, coasts out of the row and hands back."""

    input_timeout: float = setting(
        0.3, "No row estimate for this long [s] stops the rover (4.5 frames at 15 Hz).",
        minimum=0.02, maximum=5.0)
    command_timeout: float = setting(
        0.3, "A controller command older than this [s] is not forwarded.",
        minimum=0.02, maximum=5.0)
    recovery_confirm_frames: int = setting(
        3, "Near-perpendicular or lost frames in a row before the fallback takes over: one "
        "bad fit must not start a recovery.", minimum=1, maximum=100)
    resume_confirm_frames: int = setting(
        3, "Good frames in a row (with the fallback aligned) before the NMPC drives again.",
        minimum=1, maximum=100)
    end_of_row_min_travel: float = setting(
        2.0, "After this much travel [m], a lost or empty view means a gap or the row end, "
        "not a misalignment: the rover coasts straight instead of recovering.",
        minimum=0.1, maximum=100.0)
    exit_speed: float = setting(
        0.3, "Speed of the blind coast out of the row [m/s], clamped to the robot's limits "
        "like every command.", minimum=0.0, maximum=2.0)
    exit_distance: float = setting(
        1.5, "Distance coasted out of the row [m] (through the collision guard, which stops "
        "for anything in the way) before the end of the row is confirmed.",
        minimum=0.1, maximum=20.0)
    exit_beyond_width: float = setting(
        1.5, "A wide row's last plants leave the view about half its width before the row "
        "end, so the coast is at least the last row width plus this [m]: shorter stops short "
        "of the row end, longer drives further into the headland; re-measure with "
        "`vineyard-nav eval --lockstep --seeds 1 --scenarios pergola_4`.",
        minimum=0.0, maximum=10.0)
    recovery_heading_deg: float = setting(
        20.0, "A start with the row this far off the heading [deg] (fitted on "
        "recovery_row_evidence of row for recovery_confirm_frames frames) hands over to the "
        "fallback as a near-perpendicular one does, so the NMPC does not sweep the lane "
        "while it turns; 0 turns it off.", minimum=0.0, maximum=89.0)
    recovery_row_evidence: float = setting(
        1.5, "Metres of row a fit must rest on for its heading to be trusted (start check, "
        "headland test).", minimum=0.0, maximum=20.0)
    recovery_heading_travel: float = setting(
        0.1, "The start check applies only before the rover has moved this far [m]: once the "
        "NMPC drives, its heading is its own choice (a narrow-lane start turns into its "
        "lane); re-measure with `vineyard-nav eval --lockstep --seeds 1 --scenarios "
        "misaligned_start narrow_right_lane`.", minimum=0.0, maximum=20.0)
    recovery_heading_wait: float = setting(
        1.0, "At the start nothing is forwarded until a frame's heading was checked (the "
        "NMPC's command can arrive before that frame's borders); a view that never shows "
        "recovery_row_evidence of row waits at most this long [s].",
        minimum=0.0, maximum=30.0)
    headland_heading_travel: float = setting(
        2.0, "At a row end the end posts across the headland look near-perpendicular; that "
        "is the headland, not a misalignment, while the fallback is aligned or the last "
        "trusted fit, at most this many metres back, had the row within "
        "recovery_heading_deg: shorter hands a slightly skewed rover to the fallback at the "
        "row end; re-measure with `vineyard-nav eval --lockstep --seeds 1`.",
        minimum=0.0, maximum=50.0)

    rows_to_traverse: int = setting(
        1, "Rows (lanes) traversed in one mission: 1 ends at the first row end; more turn in "
        "the headland into the next lane, serpentine.", minimum=1, maximum=200)
    first_turn: str = setting(
        "left", "Side of the first headland turn; later turns alternate (serpentine).",
        choices=("left", "right"))
    row_skip: int = setting(
        0, "Lanes skipped at each turn: 0 enters the adjacent lane, 1 the one after it.",
        minimum=0, maximum=20)
    headland_depth_limit: float = setting(
        2.5, "The rover's centre never drives further than this [m] past the row end before "
        "it turns: keep it below the headland's depth minus the rover's half length.",
        minimum=0.3, maximum=20.0)
    row_end_reach: float = setting(
        0.8, "At a lost view the row ends at most the last row width plus this [m] ahead, "
        "whatever a fit resting on the headland's hedge or fence said: shorter pivots before "
        "the last plants of a row lost early (a curve), longer drives deeper into the headland "
        "when the hedge was read as more row; re-measure with `vineyard-nav eval --lockstep "
        "--seeds 3 --no-baseline --scenarios turn_left_2m curved_block`.",
        minimum=0.0, maximum=10.0)
    headland_turn_radius: float = setting(
        0.6, "The footprint's pivot circle [m] (half its diagonal: Jackal 0.33, Husky 0.6): "
        "the pivot starts this plus headland_margin past the row end.",
        minimum=0.1, maximum=3.0)
    headland_margin: float = setting(
        0.3, "Clearance [m] between the pivot circle and the row's end plants and posts.",
        minimum=0.0, maximum=3.0)
    canopy_width: float = setting(
        0.45, "One plant row's thickness [m]: the lane pitch crossed is the last fitted row "
        "width (inner border to inner border) plus this.", minimum=0.0, maximum=3.0)
    turn_speed: float = setting(
        0.25, "Speed of the headland's straight drives [m/s].", minimum=0.05, maximum=2.0)
    turn_angular_speed: float = setting(
        0.4, "Turn rate of the headland's pivots [rad/s].", minimum=0.05, maximum=3.0)
    entry_heading_deg: float = setting(
        3.0, "The NMPC takes over in the new lane only with its row within this [deg] of "
        "the heading; further off the rover pivots onto it first.", minimum=0.5, maximum=30.0)
    entry_offset: float = setting(
        0.12, "A lane centre further than this [m] to the side at entry is stepped out "
        "(pivot, drive, pivot back) before the NMPC takes over.", minimum=0.02, maximum=2.0)
    entry_capture_deg: float = setting(
        25.0, "A fit with the row further off than this [deg] is not the lane expected.",
        minimum=1.0, maximum=60.0)
    entry_confirm_frames: int = setting(
        3, "Aligned frames in a row before the NMPC takes over in the new lane.",
        minimum=1, maximum=50)
    search_step: float = setting(
        0.3, "Each creep toward the expected lane while searching for it [m].",
        minimum=0.05, maximum=2.0)
    search_distance: float = setting(
        0.9, "Total creep [m] before the turn stops and reports the lane not found.",
        minimum=0.0, maximum=5.0)
    search_sweep_deg: float = setting(
        10.0, "Heading sweep [deg] either side at each search stop; 0 turns it off.",
        minimum=0.0, maximum=45.0)
    search_wait_frames: int = setting(
        8, "Frames without the expected lane (at rest) before the next search step.",
        minimum=1, maximum=100)
    headland_blocked_timeout: float = setting(
        10.0, "A headland turn held at a standstill this long [s], by the collision guard (an "
        "obstacle in the crossing or the lane's entrance) or a blind sensor, stops and "
        "reports it; shorter gives up on a person walking past.", minimum=1.0, maximum=300.0)

    def validate(self) -> None:
        """Raise ValueError naming the first field outside its setting."""
        check_settings(self)

    def headland_turn(self) -> HeadlandTurn:
        """The state machine with this config's geometry and entry limits."""
        geometry = HeadlandGeometry(self.headland_turn_radius, self.headland_margin,
                                    self.headland_depth_limit, self.canopy_width,
                                    self.turn_speed, self.turn_angular_speed)
        capture = math.radians(self.entry_capture_deg)
        entry = EntryLimits(math.radians(self.entry_heading_deg), self.entry_offset, capture,
                            1.2, self.entry_confirm_frames, 2, self.search_step,
                            self.search_distance, math.radians(self.search_sweep_deg),
                            self.search_wait_frames)
        return HeadlandTurn(geometry, entry)
