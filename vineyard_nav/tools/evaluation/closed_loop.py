"""One closed-loop run: the simulator in this process, the node graph as real processes.

This is exactly what a rover sees: the navigation nodes are started by the same bring-up as
on the robot and talk to the simulator only through DDS. The run ends at the goal (plus a
moment for the supervisor to finish the row), at a collision, or at the wall-clock limit.
"""

from __future__ import annotations

import json
import math
import os
import random
import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vineyard_nav.core.metrics import RunLog, run_metrics
from vineyard_nav.paths import (
    FASTDDS_PROFILE_VARIABLE,
    config_file,
    dds_environment,
    scenario_file,
)
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.tools.bringup import NAVIGATION_NODES, NodeGraph
from vineyard_nav.tools.evaluation.ground_truth import ClearanceField
from vineyard_nav.tools.evaluation.multirow import mission_settings

# What drives the rover: the NMPC stack (options.nodes), or the naive baseline node alone.
CONTROLLERS = ("nmpc", "baseline")
BASELINE_NODES = ("baseline_controller",)

# The nodes that read the raw sensor (each has its own cloud_topic).
SENSOR_READERS = ("row_detector", "supervisor", "target_detector", "baseline_controller")

# A fault schedule entry: at this many seconds after the rover first moves, set these
# simulator parameters (e.g. {"fault_blackout": True}).
FaultStep = tuple[float, dict[str, Any]]


@dataclass
class ClosedLoopOptions:
    scenario: str | Scenario = "straight_1p5"
    seed: int = 0
    timeout: float = 150.0  # wall-clock seconds for the whole run
    output: Path | None = None
    camera_rate: float = 15.0
    nodes: tuple[str, ...] = NAVIGATION_NODES
    controller: str = "nmpc"  # "baseline": BASELINE_NODES instead of nodes
    # After the rover first moved, standing still this long [s] ends the run (0: never):
    # the baseline has no supervisor to finish a mission, it just stops.
    still_limit: float = 0.0
    node_parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    faults: list[FaultStep] = field(default_factory=list)
    settle_after_goal: float = 6.0  # seconds to let the supervisor finish the row
    on_progress: Callable[[float], None] | None = None  # fraction of the row done
    # Called about once a second with (elapsed, graph, simulator, monitor): soak sampling.
    on_tick: Callable[..., None] | None = None
    domain_id: int | None = None  # default: $ROS_DOMAIN_ID, else a random one
    # Niceness of the simulator's worker threads (ray casting, physics, DDS), 0 to leave
    # them be: on a rover the camera renders on its own silicon, here it shares the two
    # cores with the nodes it feeds, and at equal priority its 20 ms ray casts preempt them.
    simulator_niceness: int = 10
    # Rendering (the camera thread and Embree's workers) also at idle priority: it then runs
    # only on CPU time no node wants, as a real camera's depth costs the host nothing. The
    # physics and DDS threads stay at simulator_niceness: they move the rover and carry its
    # commands, and must keep time.
    render_at_idle_priority: bool = True
    # The robot namespace the node graph runs in (Clearpath: j100_0000); the monitor joins
    # it, so the diagnostics and the mission are read where the nodes publish them.
    namespace: str = ""
    # Simulator parameters over config/sim.yaml's: its topics and frames on a robot layout.
    simulator_parameters: dict[str, Any] = field(default_factory=dict)


@dataclass
class ClosedLoopResult:
    scenario: Scenario
    metrics: dict[str, Any]
    log: RunLog
    outcome: str
    diagnostics: dict[str, dict[str, str]]
    samples: np.ndarray  # the simulator's full ground-truth log (structured array)
    commands: np.ndarray  # (K, 3): v, omega, time of every cmd_vel the simulator received
    world: Any
    events: list[tuple[float, str]] = field(default_factory=list)
    plot: Path | None = None
    multirow_plot: Path | None = None  # the top view of a multi-row mission


def resolve_scenario(scenario: str | Scenario, seed: int) -> Scenario:
    loaded = scenario if isinstance(scenario, Scenario) else Scenario.from_yaml(
        scenario_file(scenario))
    return replace(loaded, seed=seed)


def scenario_parameters(scenario: Scenario, camera_mount) -> dict[str, dict[str, Any]]:
    """What the scenario says the navigation stack must be configured with."""
    shared: dict[str, Any] = {
        "lane_mode": str(scenario.lane_mode),
        "camera_x": float(camera_mount.x), "camera_y": float(camera_mount.y),
        "camera_z": float(camera_mount.z), "camera_roll": float(camera_mount.roll),
        "camera_pitch": float(camera_mount.pitch), "camera_yaw": float(camera_mount.yaw),
    }
    if scenario.rover == "husky":
        shared["safety_margin"] = 0.4
    parameters = {"/**": shared}
    if scenario.rover == "husky":
        parameters["/**/nmpc_controller"] = {  # as config/husky.yaml
            "footprint_circles": 3, "footprint_length": 0.99, "obstacle_clearance": 0.40}
        parameters["/**/supervisor"] = {"guard_rover_length": 0.99, "guard_rover_width": 0.67}
    if scenario.targets:
        parameters.setdefault("/**/supervisor", {})["mission"] = "traverse_and_approach"
    mission = mission_settings(scenario)
    if mission:  # a block scenario's multi-row mission, the pivot circle of its rover
        mission["headland_turn_radius"] = 0.6 if scenario.rover == "husky" else 0.35
        parameters.setdefault("/**/supervisor", {}).update(mission)
    if getattr(scenario, "sensor", "camera") == "lidar":
        parameters = _lidar_parameters(scenario, parameters)
    return parameters


def _lidar_parameters(scenario: Scenario, parameters: dict[str, dict[str, Any]]
                      ) -> dict[str, dict[str, Any]]:
    """A rover that navigates on its lidar: every node that reads the raw sensor takes the
    simulator's VLP-16 cloud, its body-frame mount and its 360-degree geometry."""
    from vineyard_nav.sim.lidar import lidar_mount

    lidar = scenario.lidar
    mount = lidar_mount(lidar.mount)
    shared = parameters["/**"]
    shared.update({
        "camera_x": float(mount.x), "camera_y": float(mount.y), "camera_z": float(mount.z),
        "camera_roll": float(mount.roll), "camera_pitch": float(mount.pitch),
        "camera_yaw": float(mount.yaw), "camera_frame": "velodyne", "input": "cloud",
        "sensor_horizontal_fov_deg": 360.0,
        "sensor_vertical_fov_deg": float(lidar.max_elevation_deg - lidar.min_elevation_deg),
        "sensor_min_range": float(lidar.min_range),
        "sensor_max_range": float(min(lidar.max_range, 200.0)),
    })
    # Node by node: config/sim.yaml names each reader's camera topic in its own section,
    # which beats a /** entry whatever the file order.
    for node in SENSOR_READERS:
        parameters.setdefault(f"/**/{node}", {})["cloud_topic"] = "/velodyne_points"
    # The camera frustum of the blind-zone memory does not describe a spinning lidar.
    parameters.setdefault("/**/row_detector", {})["obstacle_memory_enabled"] = False
    # A lidar's rings are sparse: two returns make a cell an obstacle.
    parameters.setdefault("/**/supervisor", {})["guard_min_voxel_points"] = 2
    return parameters


def write_parameters(path: Path, parameters: dict[str, dict[str, Any]]) -> Path:
    document = {key: {"ros__parameters": values} for key, values in parameters.items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def free_domain_id() -> int:
    configured = os.environ.get("ROS_DOMAIN_ID")
    return int(configured) if configured else random.randint(1, 200)


def run_closed_loop(options: ClosedLoopOptions) -> ClosedLoopResult:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from vineyard_nav.sim.node import SimulatorNode
    from vineyard_nav.tools.evaluation.monitor import GraphMonitor

    scenario = resolve_scenario(options.scenario, options.seed)
    output = options.output or Path("output") / "runs" / f"{scenario.name}_{options.seed}"
    output.mkdir(parents=True, exist_ok=True)
    domain = options.domain_id if options.domain_id is not None else free_domain_id()
    environment = {**os.environ, "ROS_DOMAIN_ID": str(domain),
                   "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "OMP_NUM_THREADS": "1"}
    # The simulator's participant lives in this process: it needs the large shared-memory
    # segments before rclpy.init, as the node processes get them from NodeGraph.
    profile = dds_environment().get(FASTDDS_PROFILE_VARIABLE)  # the user's, else ours
    if profile:
        os.environ[FASTDDS_PROFILE_VARIABLE] = profile
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    # The simulator renders and steps the rover on threads of its own; the executor only
    # delivers commands, diagnostics and parameter changes.
    executor = SingleThreadedExecutor(context=context)
    graph = None
    simulator = monitor = None
    try:
        sim_yaml = config_file("sim")
        # parameter_overrides beat the file's node-specific entries; "-p" would not.
        simulator = SimulatorNode(
            scenario=scenario, context=context, start=False,
            cli_args=["--ros-args", "--params-file", str(sim_yaml)],
            parameter_overrides=[Parameter(name, value=value) for name, value in {
                "camera_rate": float(options.camera_rate),
                **options.simulator_parameters}.items()])
        parameters = scenario_parameters(scenario, simulator.simulation.camera.mount)
        for node, values in options.node_parameters.items():
            parameters.setdefault(node, {}).update(values)
        overrides = write_parameters(output / "parameters.yaml", parameters)
        nodes = BASELINE_NODES if options.controller == "baseline" else options.nodes
        # Respawn on: the fault table kills nodes and measures the resume after respawn.
        graph = NodeGraph(params_files=[sim_yaml, overrides], nodes=nodes,
                          namespace=options.namespace, respawn=True,
                          log_directory=output / "logs", environment=environment)
        graph.start()
        simulator.start()
        monitor = GraphMonitor(context=context, namespace="/" + options.namespace.strip("/"))
        executor.add_node(simulator)
        executor.add_node(monitor)
        events = _spin(executor, simulator, monitor, graph, options)
    finally:
        if simulator is not None:
            simulator.stop()
        if graph is not None:
            graph.stop()
        diagnostics = dict(monitor.diagnostics) if monitor is not None else {}
        progress = list(monitor.progress) if monitor is not None else []
        for node in (simulator, monitor):
            if node is not None:
                executor.remove_node(node)
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    result = _evaluate(scenario, simulator, diagnostics, events)
    if mission_settings(scenario).get("rows_to_traverse", 1) > 1:
        _add_multirow(result, simulator, progress, output)
    _write(result, output)
    if simulator is not None:
        simulator.destroy_node()
    return result


def deprioritise_worker_threads(niceness: int, idle_except: Collection[int] | None = None
                                ) -> None:
    """Lower every thread of this process but the main one (which starts the node graph,
    whose processes must not inherit it); unprivileged, so niceness can only ever go up.

    With idle_except, every such thread but those ids and Fast DDS's own ("dds.*") also goes
    to SCHED_IDLE. It runs every half second, to catch threads that start late (Open3D's
    TBB workers start with the first ray cast).
    """
    if niceness <= 0 or not hasattr(os, "setpriority"):
        return
    main = threading.main_thread().native_id
    try:
        threads = [int(name) for name in os.listdir("/proc/self/task")]
    except OSError:
        return
    for thread in threads:
        if thread == main:
            continue
        try:
            if os.getpriority(os.PRIO_PROCESS, thread) < niceness:
                os.setpriority(os.PRIO_PROCESS, thread, niceness)
            if idle_except is not None and thread not in idle_except and (
                    _idle_allowed(thread)):
                os.sched_setscheduler(thread, os.SCHED_IDLE, os.sched_param(0))
        except OSError:
            pass  # the thread ended, or the system forbids it: run as it is


def _idle_allowed(thread: int) -> bool:
    if not hasattr(os, "SCHED_IDLE") or os.sched_getscheduler(thread) == os.SCHED_IDLE:
        return False
    with open(f"/proc/self/task/{thread}/comm") as comm:
        return not comm.read().startswith("dds.")


def _spin(executor, simulator, monitor, graph, options) -> list[tuple[float, str]]:
    deadline = time.monotonic() + options.timeout
    faults = sorted(options.faults, key=lambda step: step[0])
    events: list[tuple[float, str]] = []
    moving_since: float | None = None
    finished_at: float | None = None
    length = max(simulator.goal_progress, 1e-6)
    last_report = last_watch = 0.0
    still_since = time.monotonic()
    multirow = mission_settings(simulator.scenario).get("rows_to_traverse", 1) > 1
    while time.monotonic() < deadline:
        # Callbacks return at once; the timeout only sets how often an idle loop looks round.
        executor.spin_once(timeout_sec=0.02)
        if time.monotonic() - last_watch > 0.1:
            last_watch = time.monotonic()
            graph.watch()
        state = simulator.simulation.rover.state
        if abs(state.v) > 0.02 or abs(state.omega) > 0.02 or moving_since is None:
            still_since = time.monotonic()
        elif options.still_limit > 0 and time.monotonic() - still_since > options.still_limit:
            events.append((simulator.elapsed(), "stopped"))
            break
        if moving_since is None and abs(state.v) > 0.02:
            moving_since = simulator.elapsed()
            events.append((moving_since, "rover moving"))
        if moving_since is not None:
            while faults and simulator.elapsed() - moving_since >= faults[0][0]:
                _, values = faults.pop(0)
                _apply_fault(simulator, graph, dict(values))
                events.append((simulator.elapsed(), f"fault {values}"))
        if time.monotonic() - last_report > 0.5:
            last_report = time.monotonic()
            deprioritise_worker_threads(
                options.simulator_niceness,
                simulator.timekeeping_threads() if options.render_at_idle_priority else None)
            progress = float(simulator.world.progress(state.x, state.y))
            if options.on_progress:
                options.on_progress(min(max(progress / length, 0.0), 1.0))
            if options.on_tick:
                options.on_tick(simulator.elapsed(), graph, simulator, monitor)
        if simulator.outcome == "collision":
            events.append((simulator.elapsed(), "collision"))
            break
        if multirow:  # the start lane's end is the first turn, not the goal
            if monitor.behaviours and monitor.behaviours[-1] in ("mission complete",
                                                                 "mission failed"):
                events.append((simulator.elapsed(), monitor.behaviours[-1]))
                break
            continue
        if simulator.outcome == "goal_reached" and finished_at is None:
            finished_at = time.monotonic()
            events.append((simulator.elapsed(), "goal reached"))
        if finished_at is not None and (
                monitor.mission_complete or time.monotonic() - finished_at > (
                    options.settle_after_goal)):
            break
    else:
        events.append((simulator.elapsed(), "timeout"))
    # One more diagnostics period so the final statistics are in.
    end = time.monotonic() + 1.2
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return events


def _apply_fault(simulator, graph, values: dict[str, Any]) -> None:
    """Simulator parameters, or {"kill": node}: SIGKILL one of our own node processes."""
    import signal

    from rclpy.parameter import Parameter

    victim = values.pop("kill", None)
    if victim is not None:
        pid = graph.pid(victim)
        if pid is not None:
            os.kill(pid, signal.SIGKILL)
    if values:
        simulator.set_parameters(
            [Parameter(name, value=value) for name, value in values.items()])


def _evaluate(scenario: Scenario, simulator, diagnostics, events) -> ClosedLoopResult:
    rover = simulator.simulation.rover
    log = ground_truth_log(simulator.world, rover, simulator.outcome, simulator.goal_time)
    samples = rover.log_array()
    log.extras = _extras(simulator, diagnostics, log)
    metrics = run_metrics(log)
    commands = np.array(simulator.command_log, dtype=float).reshape(-1, 3)
    return ClosedLoopResult(scenario, metrics, log, simulator.outcome, diagnostics, samples,
                            commands, simulator.world, events)


def _add_multirow(result: ClosedLoopResult, simulator, progress: list, output: Path) -> None:
    """The multi-row measures and top view, from the ground truth and supervisor/progress
    (its receipt times moved onto the simulator's clock)."""
    from vineyard_nav.supervision.supervisor_config import SupervisorConfig
    from vineyard_nav.tools.evaluation.multirow import (
        from_progress,
        multirow_metrics,
        plot_multirow,
    )

    config = SupervisorConfig(**mission_settings(result.scenario))
    on_simulator_clock = [(received - simulator.started, message)
                          for received, message in progress]
    trace, record = from_progress(result.samples, on_simulator_clock, config)
    ended = result.events[-1][1] if result.events else ""
    outcome = ("collision" if result.outcome == "collision" else
               "goal_reached" if ended == "mission complete" else
               "turn_failed" if ended == "mission failed" else ended or "timeout")
    result.outcome = outcome
    result.metrics.update(multirow_metrics(result.world, trace, record, outcome))
    result.metrics["success"] = bool(result.metrics["success"])
    result.multirow_plot = plot_multirow(
        output, result.world, trace, record,
        f"{result.scenario.name} seed {result.scenario.seed}: {outcome} (DDS)")


def ground_truth_log(world, rover, outcome: str, goal_time: float | None) -> RunLog:
    """The run as the paper's evaluation sees it: from the first motion to the goal."""
    samples = rover.log_array()
    mode = world.lane_mode
    moving = np.flatnonzero(np.abs(samples["v"]) > 0.02)
    first = int(moving[0]) if len(moving) else 0
    last = len(samples) - 1
    if goal_time is not None:
        last = int(np.searchsorted(samples["time"], goal_time, side="right") - 1)
    window = samples[first:last + 1] if last >= first else samples[:1]
    x, y, yaw = window["x"], window["y"], window["yaw"]
    spec = rover.spec
    clearance_field = ClearanceField(world.collision)
    stride = max(len(window) // 1500, 1)
    clearance = np.array([
        clearance_field.clearance(px, py, pyaw, spec.length / 2, spec.width / 2)
        for px, py, pyaw in zip(x[::stride], y[::stride], yaw[::stride], strict=True)])
    clearance = np.interp(np.arange(len(window)), np.arange(len(window))[::stride], clearance)
    goal = world.goal(mode)
    return RunLog(
        time=window["time"], x=x, y=y, yaw=yaw, linear=window["v"], angular=window["omega"],
        paper_offset=np.asarray(world.paper_lateral_offset(x, y, mode), float),
        perpendicular_offset=np.asarray(world.lateral_offset(x, y, mode), float),
        heading_error=np.asarray(world.heading_error(x, y, yaw), float),
        progress=np.asarray(world.progress(x, y), float), clearance=clearance,
        goal=(float(goal[0]), float(goal[1])), reached_goal=goal_time is not None,
        collided=outcome == "collision", collision_with=", ".join(sorted(rover.collided_with)))


def _number(diagnostics, node: str, key: str) -> float:
    try:
        return float(diagnostics.get(node, {}).get(key, "nan"))
    except ValueError:
        return math.nan


def _frame_delays(simulator) -> dict[str, float]:
    """The simulator's own share of the latency: capture stamp to publish, whole run."""
    delays = np.asarray(getattr(simulator, "frame_delays", ()), dtype=float)
    if not len(delays):
        return {"frame_delay_median_ms": math.nan, "frame_delay_p95_ms": math.nan}
    return {"frame_delay_median_ms": float(np.median(delays)),
            "frame_delay_p95_ms": float(np.percentile(delays, 95))}


def _extras(simulator, diagnostics, log: RunLog) -> dict[str, float]:
    duration = float(log.time[-1] - log.time[0]) if len(log.time) > 1 else math.nan
    elapsed = simulator.run_time()  # not the node graph's shutdown after the world stopped
    return {
        "command_rate": simulator.commands_received / elapsed if elapsed > 0 else math.nan,
        "camera_rate": simulator.frames_published / elapsed if elapsed > 0 else math.nan,
        "latency_median_ms": _number(diagnostics, "supervisor", "latency_median_ms"),
        "latency_p95_ms": _number(diagnostics, "supervisor", "latency_p95_ms"),
        **_frame_delays(simulator),
        # From the frame's publication (its DDS source timestamp): the sensor's own work
        # left out, what the transport and this package add between a cloud and a command.
        "pipeline_latency_median_ms": _number(diagnostics, "supervisor",
                                              "pipeline_latency_median_ms"),
        "pipeline_latency_p95_ms": _number(diagnostics, "supervisor",
                                           "pipeline_latency_p95_ms"),
        "transport_median_ms": _number(diagnostics, "row_detector", "transport_median_ms"),
        "transport_p95_ms": _number(diagnostics, "row_detector", "transport_p95_ms"),
        "fit_p95_ms": _number(diagnostics, "row_detector", "fit_p95_ms"),
        "nmpc_median_ms": _number(diagnostics, "nmpc_controller", "solve_median_ms"),
        "nmpc_p95_ms": _number(diagnostics, "nmpc_controller", "solve_p95_ms"),
        # The NMPC's answers replaced by the fallback command: solver failures and hits of
        # its wall-time cap (max_wall_time).
        "nmpc_fallbacks": _number(diagnostics, "nmpc_controller", "fallbacks"),
        "duration": duration,
        # Ground truth: the nearest the rover came to each person (0 is contact).
        "min_person_clearance": min(simulator.simulation.person_clearances().values(),
                                    default=math.nan),
    }


def _write(result: ClosedLoopResult, output: Path) -> None:
    from vineyard_nav.tools.evaluation.plots import plot_run

    metrics = {k: v for k, v in result.metrics.items()}
    document = {"scenario": result.scenario.name, "seed": result.scenario.seed,
                "outcome": result.outcome, "metrics": metrics,
                "events": [[round(t, 2), text] for t, text in result.events]}
    (output / "metrics.json").write_text(json.dumps(document, indent=2, default=float))
    result.plot = plot_run(output / "run.png", result.world, result.log,
                           f"{result.scenario.name} (seed {result.scenario.seed}): "
                           f"{result.outcome}", metrics)
