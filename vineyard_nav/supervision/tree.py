"""The supervisor's behaviour tree: a priority selector, safest branch first.

  supervisor (selector)
  |- emergency stop     latched until an explicit start
  |- idle               not started, or stopped
  |- mission complete   end of row confirmed
  |- no data            camera / row estimate stale
  |- mission failed     the headland turn did not find the next lane: stopped, reported
  |- sensor blind       the row detector's view is blind: hold until it sees again
  |- headland turn      between rows of a multi-row mission: exit, pivot, cross, enter
  |- no passage         the NMPC sees an obstacle across the lane: hold, never drive past it
  |- exit row           after travel, coast through a lost view (or the NMPC's lost lane);
  |                     complete at the row end
  |- recover alignment  fallback P-controller until aligned
  |- approach target    the target-approach controller while it works
  |- traverse row       the NMPC
  `- hold               nothing fresh to forward
"""

from __future__ import annotations

import py_trees

from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.supervision.behaviours import (
    Check,
    Drive,
    ExitRow,
    Hold,
    Recover,
    TurnInHeadland,
    approach_requested,
    no_passage,
)
from vineyard_nav.supervision.context import Decision, Source, SupervisorContext


def _guarded(name: str, context: SupervisorContext, predicate,
             reason) -> py_trees.behaviour.Behaviour:
    """A condition with a zero-command action: the shape of every safety branch."""
    return py_trees.composites.Sequence(name, memory=False, children=[
        Check(f"{name}?", context, predicate), Hold(name, context, reason)])


def build_tree(context: SupervisorContext) -> py_trees.trees.BehaviourTree:
    root = py_trees.composites.Selector("supervisor", memory=False, children=[
        _guarded("emergency stop", context, lambda c: c.emergency_stop,
                 lambda c: "emergency stop latched; call start to clear"),
        _guarded("idle", context, lambda c: not c.started, lambda c: "not started"),
        _guarded("mission complete", context, lambda c: c.mission_complete,
                 lambda c: "row traversed; call start for the next one"),
        _guarded("no data", context, lambda c: c.row_is_stale(),
                 lambda c: "no camera frame / row estimate within "
                           f"{c.config.input_timeout:.2f} s"),
        _guarded("mission failed", context, lambda c: bool(c.mission_failed),
                 lambda c: c.mission_failed),
        _guarded("sensor blind", context, lambda c: c.row_status is RowStatus.BLIND,
                 lambda c: "the sensor cannot see; holding until the view returns"),
        TurnInHeadland(context),
        _guarded("no passage", context, no_passage,
                 lambda c: "no passage: the NMPC sees an obstacle across the lane it does "
                           "not fit past; waiting for the way ahead to clear"),
        ExitRow(context),
        Recover(context),
        py_trees.composites.Sequence("approach", memory=False, children=[
            Check("approach requested?", context, approach_requested),
            Drive("approach target", context, Source.APPROACH, "approaching a target"),
        ]),
        Drive("traverse row", context, Source.NMPC, "following the row"),
        Hold("hold", context, lambda c: f"no fresh command (row {c.row_status})"),
    ])
    return py_trees.trees.BehaviourTree(root)


class Supervisor:
    """Tick the tree on the current context; returns the decision and notes transitions."""

    def __init__(self, context: SupervisorContext | None = None) -> None:
        self.context = context or SupervisorContext()
        self.context.config.validate()
        self.tree = build_tree(self.context)
        self.tree.setup()
        self.previous: Decision | None = None

    def tick(self, now: float) -> tuple[Decision, bool]:
        """The decision for this tick and whether it differs from the last one."""
        self.context.now = now
        self.tree.tick()
        decision = self.context.decision
        changed = decision != self.previous
        self.previous = decision
        return decision, changed
