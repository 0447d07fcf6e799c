"""Closed loop in simulated time: the same core as the nodes, with no DDS and no wall clock.

The live loop's figures mix two things: what the algorithms do and what a busy two-core
machine does to them (late frames, slow solves). This loop keeps only the first. Each camera
frame is rendered, fitted, planned on and applied `latency` seconds later in simulated
time, through the supervisor's behaviour tree and the fallback, exactly as the nodes chain
them; the result is deterministic for a seed, so controller changes can be compared run
against run, and the live loop's extra error is what the machine adds. Here are the loop and
its command line; the controller seat's stand-ins for the nodes are lockstep_pilots', a run's
settings lockstep_options'.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from vineyard_nav.core.metrics import run_metrics
from vineyard_nav.sim.faults import NO_FAULTS, SensorFaults
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.tools.evaluation.closed_loop import ground_truth_log, resolve_scenario
from vineyard_nav.tools.evaluation.lockstep_options import LockstepOptions
from vineyard_nav.tools.evaluation.lockstep_pilots import BaselinePilot, NodeStack, Pilot


@dataclass
class LockstepResult:
    scenario: Scenario
    outcome: str
    metrics: dict[str, Any]
    nmpc_fallbacks: int
    log: Any
    world: Any


def run_lockstep(options: LockstepOptions) -> LockstepResult:
    return _run(options, lambda simulation, scenario: NodeStack(simulation, scenario, options))


def run_baseline_lockstep(options: LockstepOptions) -> LockstepResult:
    """The naive baseline on the same world, seed, camera rate and latency as run_lockstep:
    each frame's command reaches the rover `latency` seconds after its capture and holds
    until the next one."""
    return _run(options, lambda simulation, scenario: BaselinePilot(simulation, options))


def _run(options: LockstepOptions,
         seat: Callable[[Simulation, Scenario], Pilot]) -> LockstepResult:
    """Capture on the pilot's schedule, step the physics, judge the outcome: one loop for
    every controller, so the stack and the baseline meet exactly the same world."""
    scenario = resolve_scenario(options.scenario, options.seed)
    simulation = Simulation.from_scenario(scenario)
    world = simulation.world
    pilot = seat(simulation, scenario)
    goal_progress = float(world.progress(*world.goal(world.lane_mode)))
    rows = pilot.rows
    time_limit = options.time_limit * rows
    dt = 1.0 / options.physics_rate
    next_frame = 0.0
    outcome, goal_time, finished_at = "running", None, None
    moving_since: float | None = None
    now = stopped_since = 0.0
    paused_at: float | None = None
    while now < time_limit:
        if isinstance(pilot, NodeStack):  # an operator's stop and start (the baseline has none)
            paused_at = _pause(pilot, options.pause_in_phase, paused_at, now)
        if now >= next_frame - 1e-9:
            next_frame += pilot.frame_period
            pilot.sense(simulation, _faults_at(options.faults, now, moving_since), now)
        command = pilot.next_command(now)
        state = simulation.step(command[0], command[1], dt, now)
        pilot.moved(simulation, state, command, now, dt)
        if moving_since is None and abs(state.v) > 0.02:
            moving_since = now
        now += dt
        if state.collision:
            outcome = "collision"
            break
        if rows > 1:
            ended = pilot.mission_outcome()
            if ended is not None:
                outcome = ended
                goal_time = goal_time or state.time
                break
            continue
        reached = outcome == "running" and world.progress(state.x, state.y) >= goal_progress
        if reached and pilot.ends_at_goal:
            outcome, goal_time = "goal_reached", state.time
            break
        if _moving(command, state):
            stopped_since = now
        elif outcome == "running" and now - stopped_since > options.stopped_limit:
            outcome = "stopped"
            break
        if reached:
            outcome, goal_time, finished_at = "goal_reached", state.time, now
        if finished_at is not None and pilot.settled(now - finished_at):
            break
    log = ground_truth_log(world, simulation.rover, outcome, goal_time)
    metrics = run_metrics(log)
    pilot.add_metrics(metrics, simulation, outcome, scenario)
    return LockstepResult(scenario, outcome, metrics, pilot.fallbacks, log, world)


def _pause(stack: NodeStack, pause: tuple[str, float] | None, paused_at: float | None,
           now: float) -> float | None:
    """Stop in the given phase, start again after its seconds; when the stop came."""
    if pause is None:
        return None
    context = stack.context
    if paused_at is None and context.started and context.headland_phase().value == pause[0]:
        context.stop()
        return now
    if paused_at is not None and not context.started and now - paused_at >= pause[1]:
        context.start()
        stack.forwarder.restart()
    return paused_at


def _faults_at(faults, now: float, moving_since: float | None) -> SensorFaults:
    """The sensor faults active at `now` (their times count from the first motion)."""
    if moving_since is None:
        return NO_FAULTS
    active: dict[str, Any] = {}
    for start, end, values in faults:
        if start <= now - moving_since < end:
            active.update(values)
    return SensorFaults(**active) if active else NO_FAULTS


def _moving(command: tuple[float, float], state) -> bool:
    return (abs(command[0]) > 0.02 or abs(command[1]) > 0.02 or abs(state.v) > 0.02
            or abs(state.omega) > 0.02)


def describe(result: LockstepResult) -> str:
    m = result.metrics
    person = m.get("min_person_clearance")
    person = f", person clearance {person:.2f} m" if person is not None else ""
    refused = m.get("fallback_refused_fits")
    refused = f", fallback refused {refused:.0f} fits" if refused is not None else ""
    lost = m.get("nmpc_states", {}).get("lane_lost")
    refused += (f", NMPC lane lost {lost} answers (coasting on it "
                f"{m.get('lane_lost_coast_ticks', 0)} ticks)" if lost else "")
    return (f"{result.scenario.name} seed {result.scenario.seed}: {result.outcome}, "
            f"MAE {m['mae']:.3f} m, v_avg {m['v_avg']:.3f} m/s, omega_std "
            f"{m['omega_std']:.3f} rad/s, heading_std {m['heading_std']:.3f} rad, "
            f"min clearance {m['min_clearance']:.2f} m{person}, "
            f"NMPC fallbacks {result.nmpc_fallbacks}{refused}")


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="vineyard-nav eval lockstep", description=__doc__)
    parser.add_argument("--scenarios", nargs="*", default=["straight_1p5", "curved_1p5"])
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--latency", type=float, default=0.05)
    parser.add_argument("--guard-latency", type=float, default=0.0,
                        help="capture to the guard's view [s] (over DDS here about 0.2)")
    parser.add_argument("--static-guard", action="store_true",
                        help="the guard without its moving obstacles (for comparison)")
    parser.add_argument("--speed", type=float, default=None,
                        help="max_linear_speed with its derived settings [m/s]")
    parser.add_argument("--camera-rate", type=float, default=15.0)
    parser.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                        help="NmpcConfig overrides, e.g. angular_change_weight=20")
    arguments = parser.parse_args(argv)
    overrides = {name: float(value) for name, value in (item.split("=") for item in
                                                        arguments.set)}
    speed: dict[str, Any] = {}
    if arguments.speed is not None:
        from vineyard_nav.core.speed_settings import lockstep_overrides, speed_settings

        speed = lockstep_overrides(speed_settings(arguments.speed))
    for name in arguments.scenarios:
        for seed in range(arguments.seeds):
            options = LockstepOptions(scenario=name, seed=seed, latency=arguments.latency,
                                      guard_latency=arguments.guard_latency,
                                      camera_rate=arguments.camera_rate, **speed,
                                      moving={"enabled": not arguments.static_guard})
            options.nmpc = {**options.nmpc, **overrides}
            result = run_lockstep(options)
            print(describe(result), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
