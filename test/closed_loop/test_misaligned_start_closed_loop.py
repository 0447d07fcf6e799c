"""Recovery from a misaligned start, closed loop through real DDS.

The misaligned_start scenario (config/scenarios/misaligned_start.yaml: 30 degrees to the
left of the row, 0.15 m right of its centre) on an 8 m row instead of 20 m. Issue #5 asks
that such a start is handed to the fallback P-controller, which turns the rover back into
line with the row; the NMPC then takes over and drives to the end of the row, touching
nothing. Checked on the supervisor's logged transitions and on the simulator's ground truth.

The supervisor's log lines carry wall-clock stamps; the run's `on_tick` hook records pairs
of (simulator clock, wall clock) so that each transition can be placed on the ground truth.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pytest
import yaml

from closed_loop_runs import drive
from conftest import assert_robot_commands_within_limits, supervisor_transitions
from vineyard_nav.paths import scenario_file
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.tools.evaluation.closed_loop import ClosedLoopResult

LENGTH = 8.0  # [m] of row
DRIVING = ("fallback", "nmpc")  # the sources that steer the rover out of its start pose
# Fallback hand-back: aligned within 3 degrees (FallbackConfig.aligned_tolerance), released
# only beyond 6; on dead reckoning from the commands, so a few degrees more are allowed.
ALIGNED = math.radians(8.0)


def short_misaligned_start() -> Scenario:
    data = yaml.safe_load(scenario_file("misaligned_start").read_text())
    data["name"] = "short_misaligned_start"
    data["row"]["length"] = LENGTH
    return Scenario.from_dict(data)


@dataclass
class ClockPairs:
    """(simulator clock, wall clock) about once a second: maps log stamps onto the run."""

    pairs: list[tuple[float, float]] = field(default_factory=list)

    def __call__(self, elapsed, graph, simulator, monitor) -> None:
        self.pairs.append((simulator.elapsed(), time.time()))

    def to_simulator(self, wall: float) -> float:
        offsets = [w - s for s, w in self.pairs]
        return wall - float(np.median(offsets))


@dataclass
class Run:
    result: ClosedLoopResult
    clock: ClockPairs

    def transitions(self) -> list[tuple[float, str, str]]:
        """(simulator time, behaviour, source) of every transition the supervisor logged."""
        return [(self.clock.to_simulator(stamp), behaviour, source)
                for stamp, behaviour, source in supervisor_transitions(self.result)]

    def window(self, behaviour: str, source: str | None = None) -> tuple[float, float]:
        """Start and end of the first stretch of this behaviour (whatever its reasons) that
        begins with the given source, if any: the fallback's turn, not the few frames the
        supervisor holds ('none') to confirm the misalignment, which a loaded machine can
        split from it with a 'no data'. A 'no data' stop (a camera gap of 0.3 s on a loaded
        machine) inside the stretch does not end it: the fallback resumes after it."""
        transitions = self.transitions()
        names = [name for _, name, _ in transitions]
        starts = [index for index, (_, name, by) in enumerate(transitions)
                  if name == behaviour and source in (None, by)]
        if not starts:
            raise AssertionError(f"no '{behaviour}' from {source} in {transitions}")
        first = starts[0]
        last = first
        while last + 1 < len(names) and (names[last + 1] == behaviour or (
                names[last + 1] == "no data" and last + 2 < len(names)
                and names[last + 2] == behaviour)):
            last += 1
        end = transitions[last + 1][0] if last + 1 < len(transitions) else math.inf
        return transitions[first][0], end

    def heading_error(self, samples: np.ndarray) -> np.ndarray:
        return np.asarray(self.result.world.heading_error(
            samples["x"], samples["y"], samples["yaw"]), float)

    def between(self, first: float, last: float) -> np.ndarray:
        samples = self.result.samples
        return samples[(samples["time"] >= first) & (samples["time"] < last)]


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Run:
    clock = ClockPairs()
    result = drive(short_misaligned_start(),
                   tmp_path_factory.mktemp("misaligned_start_closed_loop"), timeout=100.0,
                   on_tick=clock)
    return Run(result, clock)


def test_the_start_really_is_thirty_degrees_off_the_row(run):
    first = run.result.samples[:1]
    assert math.degrees(run.heading_error(first)[0]) == pytest.approx(30.0, abs=0.5)


def test_the_supervisor_hands_the_start_to_the_fallback_and_then_to_the_nmpc(run):
    transitions = run.transitions()
    driving = [(behaviour, source) for _, behaviour, source in transitions
               if source in DRIVING]
    assert driving, transitions
    assert driving[0] == ("recover alignment", "fallback"), transitions
    handed_back = driving.index(("traverse row", "nmpc"))  # ValueError: never handed back
    assert all(source == "fallback" for _, source in driving[:handed_back]), transitions


def test_the_fallback_turns_the_rover_onto_the_row_before_the_nmpc_drives(run):
    start, end = run.window("recover alignment", source="fallback")
    recovering = run.between(start, end)
    assert len(recovering) > 10, (start, end)
    # The P-controller turns on the spot (no creep): the rover rotates toward the row ...
    assert np.abs(recovering["v"]).max() < 0.05, recovering[np.argmax(np.abs(recovering["v"]))]
    errors = run.heading_error(recovering)
    assert np.abs(errors[0]) > math.radians(20.0), math.degrees(errors[0])
    assert np.abs(errors[-1]) < ALIGNED, math.degrees(errors[-1])
    # ... and the rover first drives forward once the NMPC has the row, already aligned.
    nmpc_start, _ = run.window("traverse row")
    assert nmpc_start >= end - 1e-6, (nmpc_start, end)
    samples = run.result.samples
    moving = np.flatnonzero(samples["v"] > 0.1)
    assert len(moving), samples[-5:]
    first_drive = samples[moving[0]:moving[0] + 1]
    assert first_drive["time"][0] >= end - 0.2, (first_drive, end)
    assert abs(run.heading_error(first_drive)[0]) < ALIGNED, first_drive


def test_the_heading_converges_to_the_row_and_stays_there(run):
    log = run.result.log  # from the first motion to the goal
    progress, error = np.asarray(log.progress), np.abs(np.asarray(log.heading_error))
    settled = (progress > 3.0) & (progress < LENGTH - 0.5)
    assert settled.sum() > 50, progress[-1]
    assert np.median(error[settled]) < math.radians(5.0), math.degrees(np.median(
        error[settled]))
    assert error[settled].max() < math.radians(15.0), math.degrees(error[settled].max())


def test_the_rover_reaches_the_goal_without_a_collision(run):
    result = run.result
    assert result.outcome == "goal_reached", (result.events, result.metrics)
    assert result.metrics["success"] and not result.metrics["collided"], result.metrics
    assert result.metrics["min_clearance"] > 0.03, result.metrics


def test_every_command_the_robot_got_was_finite_and_within_limits(run):
    assert_robot_commands_within_limits(run.result.commands, fewest=100)
