"""Stop, start and the latched emergency stop while moving, closed loop through real DDS.

The simulator runs here, every navigation node is its own process. An operator, driven by
the closed loop's once-a-second-or-so `on_tick` hook, works the supervisor the way a person
at the rover would: it calls the supervisor's std_srvs/Trigger `stop` service mid-row, then
`start`; further on it sends `emergency_stop` true (std_msgs/Bool), releases it with false,
and only later calls `start`. Its clients and its publisher live on the run's own graph
monitor node, so they share the run's domain and executor: no second context or thread.

Times are the simulator's clock (the clock of its ground truth and of the commands it
received); the supervisor's log lines carry wall-clock stamps, compared with wall times.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pytest
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from closed_loop_runs import SHORT_ROW, drive
from conftest import assert_robot_commands_within_limits, supervisor_transitions
from vineyard_nav.tools.evaluation.closed_loop import ClosedLoopResult

# The short row, started on its centre line and heading.
ROW = {**SHORT_ROW, "name": "start_stop_straight",
       "start": {"along": 0.5, "offset": 0.0, "heading_deg": 0.0}}
STOP_AT = 2.0  # progress along the row [m] at which `stop` is called
ESTOP_AT = 3.5  # ... and the emergency stop sent, after the restart
STOPPED_FOR = 3.0  # [s] between `stop` and `start`
ESTOP_HELD = 1.0  # [s] between e-stop true and e-stop false
RELEASED_FOR = 2.5  # [s] between e-stop false and `start`
CRUISING = 0.2  # [m/s] the rover must be at least this fast when a stop is requested
STOP_LIMIT = 0.5  # [s] the requirement for a zero command at the wheels
AT_REST = 0.01  # [m/s]


@dataclass
class Operator:
    """Calls the services and sends the e-stop when the rover is where the test wants it."""

    phase: str = "drive to the stop"
    times: dict[str, float] = field(default_factory=dict)  # simulator clock
    wall: dict[str, float] = field(default_factory=dict)  # time.time()
    replies: dict[str, object] = field(default_factory=dict)  # service futures
    releases_sent: int = 0
    node: object = None

    def __call__(self, elapsed, graph, simulator, monitor) -> None:
        if self.node is None:
            self.node = monitor
            self.stop = monitor.create_client(Trigger, "/supervisor/stop")
            self.start = monitor.create_client(Trigger, "/supervisor/start")
            self.estop = monitor.create_publisher(Bool, "emergency_stop", 10)
            return
        state = simulator.simulation.rover.state
        progress = float(simulator.world.progress(state.x, state.y))
        now = simulator.elapsed()
        if self.phase == "drive to the stop":
            if progress >= STOP_AT and state.v > CRUISING and self.stop.service_is_ready():
                self._note("stop", simulator)
                self.replies["stop"] = self.stop.call_async(Trigger.Request())
                self.phase = "stopped"
        elif self.phase == "stopped":
            if now - self.times["stop"] >= STOPPED_FOR and self.start.service_is_ready():
                self._note("start", simulator)
                self.replies["start"] = self.start.call_async(Trigger.Request())
                self.phase = "drive to the e-stop"
        elif self.phase == "drive to the e-stop":
            if progress >= ESTOP_AT and state.v > CRUISING and (
                    self.estop.get_subscription_count() > 0):
                self._note("estop", simulator)
                self.estop.publish(Bool(data=True))
                self.phase = "e-stopped"
        elif self.phase == "e-stopped" and now - self.times["estop"] >= ESTOP_HELD:
            self._note("release", simulator)
            self.phase = "released"
        if self.phase == "released":
            # The e-stop button let go, reported on every tick until the explicit start.
            self.estop.publish(Bool(data=False))
            self.releases_sent += 1
            if now - self.times["release"] >= RELEASED_FOR and self.start.service_is_ready():
                self._note("restart", simulator)
                self.replies["restart"] = self.start.call_async(Trigger.Request())
                self.phase = "drive to the goal"

    def _note(self, name: str, simulator) -> None:
        self.times[name] = simulator.elapsed()
        self.wall[name] = time.time()


@dataclass
class Run:
    result: ClosedLoopResult
    operator: Operator

    def behaviours(self) -> list[tuple[float, str, str]]:
        """(wall stamp, behaviour, source) of every transition the supervisor logged."""
        return supervisor_transitions(self.result)

    def stop_latency(self, since: str, until: str) -> float:
        """Seconds from the request until the commands at the wheels were zero for good.

        Not simply the first zero: on a loaded machine the supervisor sends a zero now and
        then by itself ("hold", "no data") while the rover drives, and one of those can
        arrive before the request has taken effect.
        """
        first, last = self.operator.times[since], self.operator.times[until]
        window = self.commands_between(first, last)
        moving = np.flatnonzero(np.any(window[:, :2] != 0.0, axis=1))
        settled = window[moving[-1] + 1:] if len(moving) else window
        return float(settled[0, 2] - first) if len(settled) else math.inf

    def commands_between(self, first: float, last: float) -> np.ndarray:
        commands = self.result.commands
        return commands[(commands[:, 2] >= first) & (commands[:, 2] < last)]

    def samples_between(self, first: float, last: float) -> np.ndarray:
        samples = self.result.samples
        return samples[(samples["time"] >= first) & (samples["time"] < last)]


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Run:
    operator = Operator()
    result = drive(ROW, tmp_path_factory.mktemp("start_stop_closed_loop"), timeout=100.0,
                   on_tick=operator)
    return Run(result, operator)


def _stopped_and_held(run: Run, since: str, until: str) -> None:
    """Zero command within STOP_LIMIT, only zero commands after it, the rover at rest."""
    times = run.operator.times
    latency = run.stop_latency(since, until)
    late = run.commands_between(times[since] + STOP_LIMIT, times[until])
    assert latency <= STOP_LIMIT, (since, latency, late[np.any(late[:, :2] != 0.0, axis=1)])
    first_zero = times[since] + latency
    # Zero from then on: a few zeros so the robot stops, then silence, so that other cmd_vel
    # publishers and twist_mux inputs can take over while no mission runs.
    held = run.commands_between(first_zero, times[until])
    assert 1 <= len(held) <= 10, (len(held), first_zero, times)
    assert np.all(held[:, :2] == 0.0), held
    samples = run.samples_between(first_zero, times[until])
    rest = np.flatnonzero(np.abs(samples["v"]) < AT_REST)
    assert len(rest), samples[-5:]
    resting = samples[rest[0]:]
    # From 0.4 m/s the Jackal brakes in about 0.3 s once the zero command is in.
    assert resting["time"][0] - first_zero < 1.0, (resting[0], first_zero)
    assert resting["time"][-1] - resting["time"][0] > 1.0, resting[-1]
    assert np.abs(resting["v"]).max() < AT_REST, resting[np.argmax(np.abs(resting["v"]))]
    moved = math.hypot(resting["x"][-1] - resting["x"][0], resting["y"][-1] - resting["y"][0])
    assert moved < 0.02, moved


def _moves_again(run: Run, since: str) -> None:
    samples = run.samples_between(run.operator.times[since], math.inf)
    assert np.any(samples["v"] > CRUISING), samples[-5:]


def test_the_operator_worked_every_step_while_the_rover_was_moving(run):
    operator = run.operator
    assert operator.phase == "drive to the goal", (operator.phase, run.result.events)
    for name, message in (("stop", "stopped"), ("start", "started"), ("restart", "started")):
        reply = operator.replies[name]
        assert reply.done() and reply.result().success, name
        assert reply.result().message == message
    assert operator.releases_sent >= 3


def test_stop_service_zeroes_the_command_within_half_a_second_and_start_resumes(run):
    _stopped_and_held(run, "stop", "start")
    _moves_again(run, "start")


def test_emergency_stop_latches_through_its_release_until_an_explicit_start(run):
    _stopped_and_held(run, "estop", "restart")
    times = run.operator.times
    # Still at rest the whole time the e-stop was released but no start had come.
    released = run.samples_between(times["release"], times["restart"])
    assert len(released) and np.abs(released["v"]).max() < AT_REST
    _moves_again(run, "restart")


def test_the_supervisor_logged_each_transition_in_order(run):
    wall = run.operator.wall
    behaviours = run.behaviours()

    def first(name: str, since: float) -> float:
        stamps = [stamp for stamp, behaviour, _ in behaviours
                  if behaviour == name and stamp >= since]
        assert stamps, (name, since, behaviours)
        return stamps[0]

    idle = first("idle", wall["stop"])
    assert idle < wall["start"], (idle, wall)
    assert first("traverse row", wall["start"]) < wall["estop"], behaviours
    estop = first("emergency stop", wall["estop"])
    assert estop < wall["release"], (estop, wall)
    # Latched: nothing but the emergency stop from then until the explicit start.
    between = [b for b in behaviours if estop <= b[0] < wall["restart"]]
    assert {behaviour for _, behaviour, _ in between} == {"emergency stop"}, between
    first("traverse row", wall["restart"])  # driving again after the explicit start


def test_the_rover_reaches_the_goal_without_a_collision(run):
    result = run.result
    assert result.outcome == "goal_reached", (result.events, result.metrics)
    assert result.metrics["success"] and not result.metrics["collided"], result.metrics
    assert result.metrics["min_clearance"] > 0.05, result.metrics


def test_every_command_the_robot_got_was_finite_and_within_limits(run):
    assert_robot_commands_within_limits(run.result.commands, fewest=100)
