"""The controller seat of the lock-step loop: the node graph's cores, or the naive baseline.

NodeStack stands in for the navigation nodes (row detector, NMPC, fallback, supervisor with
its collision guard) and chains their cores as the node graph does, each step on simulated
time; BaselinePilot is the naive baseline the evaluation beats. They are apart from the loop
(lockstep), which owns the sensing schedule, physics, faults and outcome, so both meet exactly
the same world and a change to one node's stand-in is read here beside the others.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from vineyard_nav.core.baseline import BaselineCommand, BaselineConfig, BaselineController
from vineyard_nav.core.cloud_codec import pack_rgb
from vineyard_nav.core.collision_guard import CollisionGuard
from vineyard_nav.core.collision_guard_config import CollisionGuardConfig
from vineyard_nav.core.fallback import FallbackConfig, FallbackController
from vineyard_nav.core.geometry import Lane, LaneMode, RowStatus
from vineyard_nav.core.headland import HeadlandPhase
from vineyard_nav.core.lane_tracking import LaneTrackerConfig, tracker_consistency
from vineyard_nav.core.moving_obstacles import MovingObstacleConfig
from vineyard_nav.core.nmpc_config import NmpcConfig, VelocityLimits
from vineyard_nav.core.nmpc_status import result_state
from vineyard_nav.core.obstacle_evidence import ObstacleEvidence
from vineyard_nav.core.obstacle_memory import ObstacleMemory, ObstacleMemoryConfig
from vineyard_nav.core.odometry import MotionHistory
from vineyard_nav.core.row_fitting import (
    RowFitResult,
    RowFitter,
    RowFitterConfig,
)
from vineyard_nav.core.row_following import RowFollower, RowFrameInput
from vineyard_nav.core.sensor_model import SensorModel, SensorModelConfig
from vineyard_nav.core.transforms import transform_points
from vineyard_nav.sim.faults import SensorFaults
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.supervision.context import Source, SupervisorContext
from vineyard_nav.supervision.forwarding import CommandForwarder
from vineyard_nav.supervision.supervisor_config import SupervisorConfig
from vineyard_nav.supervision.tree import Supervisor
from vineyard_nav.tools.evaluation.lockstep_options import LockstepOptions
from vineyard_nav.tools.evaluation.multirow import (
    MultiRowTrace,
    mission_settings,
    multirow_metrics,
    plot_multirow,
)

TRUSTED = (RowStatus.OK, RowStatus.ONE_SIDE_MISSING)
ENTRY_EVIDENCE = 1.0  # metres of row a fit must rest on to count for the headland's entry
LANE_LOST_COAST = "row end: the NMPC lost the lane"  # the supervisor's reason (ExitRow)


class Pilot:
    """The controller seat of the lock-step loop: what varies between the stack and the
    baseline; the sensing schedule, physics, faults and outcome are the loop's. The defaults
    are a single-row controller whose run ends on the goal line, before a stall is judged."""

    rows = 1
    frame_period: float
    ends_at_goal = True
    fallbacks = 0

    def sense(self, simulation: Simulation, faults: SensorFaults, now: float) -> None:
        raise NotImplementedError

    def next_command(self, now: float) -> tuple[float, float]:
        raise NotImplementedError

    def moved(self, simulation: Simulation, state, command: tuple[float, float], now: float,
              dt: float) -> None:
        """After the physics step from `now`."""

    def mission_outcome(self) -> str | None:
        """How a multi-row mission ended, or None while it runs."""
        return None

    def settled(self, since_goal: float) -> bool:
        """Whether a run `since_goal` seconds past the goal line ends now."""
        return True

    def add_metrics(self, metrics: dict[str, Any], simulation: Simulation, outcome: str,
                    scenario: Scenario) -> None:
        """The controller's own figures beside the run's."""


class NodeStack(Pilot):
    """Row fitter, row follower, fallback and supervisor wired as the node graph wires them."""

    def __init__(self, simulation: Simulation, scenario: Scenario, options: LockstepOptions):
        self.options = options
        husky = scenario.rover == "husky"
        margin = 0.4 if husky else 0.3
        footprint = ({"footprint_circles": 3, "footprint_length": 0.99, "obstacle_clearance": 0.40}
                     if scenario.rover == "husky" else  # as config/<robot>.yaml
                     {"footprint_circles": 2, "footprint_length": 0.508,
                      "obstacle_clearance": 0.28})
        lane_mode = LaneMode(str(scenario.lane_mode))
        limits = VelocityLimits(0.0, options.max_linear_speed, 0.5)
        self.lidar = scenario.sensor == "lidar"
        if self.lidar:  # a body-frame sensor seeing all around, as the closed loop sets it
            lidar = scenario.lidar
            self.camera_to_base = simulation.lidar.lidar_to_base
            sensor = SensorModel(SensorModelConfig(
                horizontal_fov_deg=360.0,
                vertical_fov_deg=lidar.max_elevation_deg - lidar.min_elevation_deg,
                min_range=lidar.min_range, max_range=min(lidar.max_range, 200.0)),
                self.camera_to_base)
        else:
            self.camera_to_base = simulation.camera.mount.matrix(optical=True)
            sensor = SensorModel(SensorModelConfig(),
                                 simulation.camera.mount.matrix(optical=False))
        self.fitter = RowFitter(RowFitterConfig(safety_margin=margin, lane_mode=lane_mode,
                                                traversable_vegetation=True),  # as sim.yaml
                                sensor)
        # The row detector's memory of obstacles the camera lost sight of up close.
        self.memory = ObstacleMemory(self.camera_to_base,
                                     ObstacleMemoryConfig(enabled=not self.lidar))
        self.evidence = ObstacleEvidence()
        self.motion = MotionHistory()
        self.memory_stamp: float | None = None
        tracker = LaneTrackerConfig(**options.tracker)
        # No wall-time cap: a solve's outcome must not depend on how busy the machine is.
        self.follower = RowFollower(
            NmpcConfig(**{"limits": limits, "safety_margin": margin, "max_wall_time": 10.0,
                          **footprint,
                          **options.nmpc}),
            tracker)
        # The fallback judges a new fit's direction by the lane tracker's limits, as the
        # supervisor does.
        self.fallback = FallbackController(FallbackConfig(angular_velocity_max=0.5),
                                           tracker_consistency(tracker))
        mission = {**mission_settings(scenario), **options.supervisor}
        if husky and "headland_turn_radius" not in mission:
            mission["headland_turn_radius"] = 0.6
        elif "headland_turn_radius" not in mission:
            mission["headland_turn_radius"] = 0.35  # half the Jackal's diagonal
        self.context = SupervisorContext(config=SupervisorConfig(**mission),
                                         consistency=tracker_consistency(tracker))
        self.context.start()
        self.supervisor = Supervisor(self.context)
        self.fallbacks = 0
        self.solve_times: list[float] = []  # [s], every NMPC step's
        # The supervisor's collision guard on its own view of the camera, as the node runs it.
        self.guard = CollisionGuard(
            CollisionGuardConfig(rover_length=0.99 if husky else 0.508,
                                 rover_width=0.67 if husky else 0.43,
                                 traversable_vegetation=True,  # as config/sim.yaml
                                 min_voxel_points=2 if self.lidar else 3),
            sensor, moving=MovingObstacleConfig(**options.moving))
        self.forwarder = CommandForwarder(limits, self.guard)
        self.guard_stamp: float | None = None
        self.guard_states: dict[str, int] = {}
        self.statuses: list[tuple[float, str]] = []  # (time, row status) of every frame
        self.nmpc_states: dict[str, int] = {}  # answers per NMPC state (core.nmpc_status)
        self.lane_lost_coast = 0  # supervisor ticks coasting on the NMPC's lost lane
        self.last_command_time: float | None = None
        self.row_index = 0
        self.rows = self.context.config.rows_to_traverse
        self.trace = MultiRowTrace()
        self.frame_period = (1.0 / scenario.lidar.rate if self.lidar
                             else 1.0 / options.camera_rate)
        self.publish_period = 1.0 / options.publish_rate
        # (due, capture stamp, fit) of the frames whose command is still `latency` away.
        self.pending: deque[tuple[float, float, RowFitResult]] = deque()
        # (due, capture stamp, points, rgb) of the frames still `guard_latency` away.
        self.guard_pending: deque[tuple[float, float, Any, Any]] = deque()
        self.next_publish = 0.0
        self.applied = (0.0, 0.0)

    def observe(self, points, rgb, stamp: float) -> None:
        """The guard's view of one frame, moved by the motion since the last one."""
        motion = (self.forwarder.odometer.motion(self.guard_stamp, stamp)
                  if self.guard_stamp is not None else None)
        self.guard_stamp = stamp
        colours = pack_rgb(rgb) if rgb is not None else None
        self.guard.observe(points, self.camera_to_base, stamp, colours, motion=motion)

    def note_odometry(self, now: float, sample) -> None:
        """The base's wheel odometry, to every odometer as the nodes take odom_topic."""
        if sample is None:
            return
        self.forwarder.odometer.add_odometry(now, sample.linear, sample.angular)
        self.follower.note_odometry(now, sample.linear, sample.angular)

    def fit(self, points, rgb, stamp: float) -> RowFitResult:
        """What the row detector node does with one frame: fit, keep the obstacle points
        with evidence, then add remembered points."""
        if self.lidar:
            result = self.fitter.fit(transform_points(points, self.camera_to_base))
        else:
            result = self.fitter.fit_camera(points, self.camera_to_base, pack_rgb(rgb))
        motion = (self.motion.motion(self.memory_stamp, stamp)
                  if self.memory_stamp is not None else None)
        self.memory_stamp = stamp
        return self.memory.remembered(self.evidence.confirmed(result, motion), motion,
                                      None if self.lidar else points, stamp)

    def on_frame(self, result: RowFitResult, stamp: float, now: float) -> None:
        """What the row detector, NMPC and fallback nodes do with one fitted frame."""
        status = result.status
        self.statuses.append((now, status.value))
        self.context.note_row_status(status, now)
        borders = (Lane(result.left_border, result.right_border)
                   if result.left_border and result.right_border else None)
        extent = result.seen_extent
        seen = extent[1] - extent[0] if extent is not None else None
        if status is RowStatus.OK and borders is not None:
            self.context.note_row_width(borders)
        self.context.note_row_extent(extent)
        trusted = status in TRUSTED and borders is not None and (seen or 0.0) >= ENTRY_EVIDENCE
        middle = borders.middle if borders is not None else None
        self.context.note_lane(trusted, middle.angle if middle else None,
                               middle.intercept * math.cos(middle.angle) if middle else None)
        self.context.note_row_heading(borders.middle.angle if borders is not None else None,
                                      seen if seen is not None else 0.0)
        if status in TRUSTED and borders is not None and seen is not None and seen >= 1.5:
            self.fallback.set_row_line(borders.middle, seen)
        elif status is RowStatus.NEAR_PERPENDICULAR and self.fallback.heading_error is None:
            seed = result.direction_borders(
                self.fitter.last_row_width or self.fitter.config.nominal_row_width)
            if seed is not None:  # as the row detector and fallback nodes do
                self.fallback.seed_row_line(seed.middle)
        fallback = self.fallback.step(0.0)
        self.context.note_command(Source.FALLBACK, *fallback.command, now)
        self.context.fallback_aligned = bool(fallback.aligned)
        if not status.has_lane:
            self.follower.reset(keep_tracks=True)
            self.context.note_command(Source.NMPC, 0.0, 0.0, now)
            self.context.note_nmpc_state(result_state(None), now)  # as on nmpc/status
            return
        answer = self.follower.step(
            RowFrameInput(result.lane, borders, result.obstacle_points, stamp, seen), now)
        self.fallbacks += int(answer.used_fallback)
        self.solve_times.append(answer.solve_time)
        self.context.note_command(Source.NMPC, *answer.command, now)
        state = result_state(answer)
        self.nmpc_states[state.value] = self.nmpc_states.get(state.value, 0) + 1
        self.context.note_nmpc_state(state, now)

    def command(self, now: float) -> tuple[float, float]:
        """The supervisor's forward: the active source's fresh command (else zero) through
        the same clamp, guard and odometer as the node."""
        decision, _ = self.supervisor.tick(now)
        self.lane_lost_coast += int(decision.reason.startswith(LANE_LOST_COAST))
        wanted = (0.0, 0.0)
        if decision.source is not Source.NONE:
            command = self.context.fresh_command(decision.source)
            if command is not None:
                wanted = (command.linear, command.angular)
        sent = self.forwarder.forward(*wanted, now, driving=decision.source is not Source.NONE)
        self.context.note_forwarded(wanted, (sent.linear, sent.angular), now)
        self.context.travelled = self.forwarder.travelled
        if self.last_command_time is not None:
            self.context.note_motion(self.forwarder.odometer.motion(self.last_command_time, now))
        self.last_command_time = now
        if self.context.row_index != self.row_index:  # a new lane: the old tracks are gone
            self.row_index = self.context.row_index
            self.follower.reset()
        # supervisor/progress's phase, as the row detector hears it.
        self.fitter.set_in_row(self.context.headland_phase() is HeadlandPhase.IN_ROW)
        state = "blocked" if sent.blocked else sent.guard.state.value
        self.guard_states[state] = self.guard_states.get(state, 0) + 1
        return sent.linear, sent.angular

    def sense(self, simulation: Simulation, faults: SensorFaults, now: float) -> None:
        """One capture: the guard sees it at once, the fit's command is `latency` away."""
        if self.lidar:
            points, rgb = simulation.scan(faults).valid_points(), None
        else:
            frame = simulation.capture(faults=faults)
            points, rgb = frame.points, frame.rgb
        if self.options.guard_latency > 0.0:
            self.guard_pending.append((now + self.options.guard_latency, now, points, rgb))
        else:
            self.observe(points, rgb, now)
        self.pending.append((now + self.options.latency, now, self.fit(points, rgb, now)))

    def next_command(self, now: float) -> tuple[float, float]:
        """The fits now due, then the supervisor's forward on a fresh fit or its repeat."""
        while self.guard_pending and self.guard_pending[0][0] <= now + 1e-9:
            _, stamp, points, rgb = self.guard_pending.popleft()
            self.observe(points, rgb, stamp)
        fresh = False
        while self.pending and self.pending[0][0] <= now + 1e-9:
            _, stamp, result = self.pending.popleft()
            self.on_frame(result, stamp, now)
            fresh = True
        if fresh or now >= self.next_publish - 1e-9:
            self.next_publish = now + self.publish_period
            self.applied = self.command(now)
            self.follower.note_applied(now, *self.applied)
            self.motion.add(now, *self.applied)
        return self.applied

    def moved(self, simulation: Simulation, state, command: tuple[float, float], now: float,
              dt: float) -> None:
        """The physics step from `now`: the fallback's dead reckoning, the wheel odometry,
        the trace."""
        self.fallback.advance(command[1], dt, command[0])
        if self.options.odometry:
            self.note_odometry(now, simulation.odometry_sample())
        after = now + dt
        odometry = simulation.odometry_sample()
        if odometry is not None:  # as the node's odom subscription feeds it
            self.forwarder.odometer.add_odometry(after, odometry.linear, odometry.angular)
        self.trace.add(after, state.x, state.y, state.yaw, self.context)

    ends_at_goal = False

    def mission_outcome(self) -> str | None:
        if self.context.mission_complete or self.context.mission_failed:
            return "goal_reached" if self.context.mission_complete else "turn_failed"
        return None

    def settled(self, since_goal: float) -> bool:
        return self.context.mission_complete or since_goal > self.options.settle_after_goal

    def add_metrics(self, metrics: dict[str, Any], simulation: Simulation, outcome: str,
                    scenario: Scenario) -> None:
        metrics["guard_states"] = dict(self.guard_states)
        metrics["nmpc_states"] = dict(self.nmpc_states)
        metrics["lane_lost_coast_ticks"] = self.lane_lost_coast
        metrics["row_statuses"] = self.statuses
        metrics["min_person_clearance"] = min(simulation.person_clearances().values(),
                                              default=float("nan"))
        ticks = sum(self.guard_states.values())
        # The share of the supervisor's ticks the collision guard blocked: a rover that stops
        # in an open lane is usually held by the guard, not by the NMPC.
        metrics["guard_blocked_fraction"] = (self.guard_states.get("blocked", 0) / ticks
                                             if ticks else 0.0)
        metrics.update(solver_metrics(self.solve_times, self.fallbacks))
        # Short fits the fallback refused as a turn the row cannot make: 0 means its commands
        # were those of a fallback that trusts every fit.
        metrics["fallback_refused_fits"] = float(self.fallback.refused)
        if self.rows > 1:
            world = simulation.world
            metrics.update(multirow_metrics(world, self.trace, self.context, outcome))
            if self.options.output is not None:
                plot_multirow(self.options.output, world, self.trace, self.context,
                              f"{scenario.name} seed {scenario.seed}: {outcome}")


class BaselinePilot(Pilot):
    """The naive baseline in the loop's controller seat: each frame's command reaches the
    rover `latency` seconds after its capture and holds until the next one."""

    def __init__(self, simulation: Simulation, options: LockstepOptions) -> None:
        self.controller = BaselineController(BaselineConfig(**options.baseline))
        self.camera_to_base = simulation.camera.camera_to_base
        self.frame_period = 1.0 / options.camera_rate
        self.latency = options.latency
        self.pending: deque[tuple[float, BaselineCommand]] = deque()
        self.applied = (0.0, 0.0)

    def sense(self, simulation: Simulation, faults: SensorFaults, now: float) -> None:
        frame = simulation.capture(faults=faults)
        self.pending.append((now + self.latency,
                             self.controller.step(frame.points, self.camera_to_base, now)))

    def next_command(self, now: float) -> tuple[float, float]:
        while self.pending and self.pending[0][0] <= now + 1e-9:
            self.applied = self.pending.popleft()[1].command
        return self.applied


def solver_metrics(solve_times: list[float], fallbacks: int) -> dict[str, float]:
    """The NMPC's solve times on this machine [ms] and how often its answer was replaced
    (solver failure or wall-time cap: the fallback command), as the node's diagnostics
    report them."""
    times = np.asarray(solve_times, dtype=float) * 1e3
    return {"nmpc_median_ms": float(np.median(times)) if len(times) else math.nan,
            "nmpc_p95_ms": float(np.percentile(times, 95)) if len(times) else math.nan,
            "nmpc_fallbacks": float(fallbacks)}
