"""What the supervisor reports on /diagnostics: the mission's state and the collision guard's.

Key-value figures built from the supervisor's state alone, without a message type, so the
node only adds its latencies and publishes them; the keys are what rqt_robot_monitor shows
and what the bring-up checks and field notes read.
"""

from __future__ import annotations

import math

from vineyard_nav.core.collision_guard import GuardDecision, GuardView
from vineyard_nav.supervision.context import SupervisorContext


def mission_status(context: SupervisorContext, commands_sent: int) -> dict[str, object]:
    """The behaviour in charge, the mission and its multi-row progress."""
    decision = context.decision
    return {
        "behaviour": decision.behaviour, "source": decision.source.value,
        "mission": context.mission.value,
        "mission_complete": context.mission_complete,
        "travelled_m": context.travelled, "commands_sent": commands_sent,
        **{f"mission_{key}": value for key, value in context.progress().items()
           if not key.startswith("mission")},
        "mission_failed": context.mission_failed,
    }


def guard_status(last: GuardDecision | None, view: GuardView | None, blocked: bool,
                 odometry_fresh: bool, odometry_rejected: int, frames_skipped: int,
                 now: float) -> dict[str, object]:
    """The guard's last decision, its view's age and what the odometer moves it by."""
    return {
        "guard_state": last.state.value if last is not None else "none",
        "guard_reason": last.reason if last is not None else "",
        "guard_free_distance_m": last.free_distance if last is not None else math.inf,
        "guard_nearest_m": last.nearest_distance if last is not None else math.inf,
        "guard_view_age_s": now - view.stamp if view is not None else math.inf,
        "guard_view_blind": view.view.blind if view is not None else True,
        "guard_obstacle_points": len(view.obstacles) if view is not None else 0,
        "blocked": blocked,
        "motion_source": "odometry" if odometry_fresh else "commands",
        "odometry_rejected": odometry_rejected,
        "guard_frames_skipped": frames_skipped,
    }
