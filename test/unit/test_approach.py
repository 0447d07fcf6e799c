"""Target approach in a kinematic closed loop: a unicycle with first-order actuator lag, a
camera that only sees what is inside its 87 degree field of view, and noisy detections; in a
narrow vine row, the row corridor as the row detector reports it and the approach's NMPC."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vineyard_nav.core.approach import TargetApproach
from vineyard_nav.core.approach_config import (
    ApproachOutput,
    ApproachState,
    RowCorridor,
    StopPose,
    TargetApproachConfig,
)
from vineyard_nav.core.approach_geometry import stop_stand_off
from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.core.nmpc_config import NmpcConfig, VelocityLimits
from vineyard_nav.core.nmpc_controller import NmpcController
from vineyard_nav.core.targets import TargetDetection

DT = 0.05  # 20 Hz control
CAMERA_EVERY = 2  # 10 Hz detections
CAMERA_X = 0.25
HALF_FOV = math.radians(43.5)
ROW_SPEED = 0.3
JACKAL = (0.508, 0.430)
HUSKY = (0.990, 0.670)


@dataclass
class Rover:
    """World pose and actual velocities; commands reach the wheels through a first-order lag."""

    x: float = 0.0
    y: float = 0.0
    heading: float = 0.0
    linear: float = ROW_SPEED
    angular: float = 0.0
    lag: float = 0.2
    size: tuple[float, float] = JACKAL

    def step(self, command: tuple[float, float], dt: float, substeps: int = 5) -> None:
        blend = 1.0 - math.exp(-dt / substeps / self.lag)
        for _ in range(substeps):
            self.linear += blend * (command[0] - self.linear)
            self.angular += blend * (command[1] - self.angular)
            self.heading += 0.5 * self.angular * dt / substeps
            self.x += self.linear * math.cos(self.heading) * dt / substeps
            self.y += self.linear * math.sin(self.heading) * dt / substeps
            self.heading += 0.5 * self.angular * dt / substeps

    def to_local(self, x: float, y: float) -> tuple[float, float]:
        dx, dy = x - self.x, y - self.y
        cosine, sine = math.cos(self.heading), math.sin(self.heading)
        return cosine * dx + sine * dy, -sine * dx + cosine * dy

    def footprint(self, samples: int = 50) -> np.ndarray:
        """Points on the footprint's outline, in the world."""
        half_length, half_width = 0.5 * self.size[0], 0.5 * self.size[1]
        t = np.linspace(-1.0, 1.0, samples)
        sides = [np.column_stack((t * half_length, np.full(samples, s * half_width)))
                 for s in (-1, 1)]
        ends = [np.column_stack((np.full(samples, s * half_length), t * half_width))
                for s in (-1, 1)]
        local = np.concatenate(sides + ends)
        cosine, sine = math.cos(self.heading), math.sin(self.heading)
        return np.column_stack((self.x + cosine * local[:, 0] - sine * local[:, 1],
                                self.y + sine * local[:, 0] + cosine * local[:, 1]))


@dataclass
class Box:
    """A fruit box aligned with the row (world x)."""

    x: float
    y: float
    length: float = 0.5
    width: float = 0.35
    height: float = 0.3

    def corners(self) -> list[tuple[float, float]]:
        return [(self.x + sx * 0.5 * self.length, self.y + sy * 0.5 * self.width)
                for sx in (-1, 1) for sy in (-1, 1)]

    def clearance(self, rover: Rover) -> float:
        outline = rover.footprint()
        gap_x = np.maximum(np.abs(outline[:, 0] - self.x) - 0.5 * self.length, 0.0)
        gap_y = np.maximum(np.abs(outline[:, 1] - self.y) - 0.5 * self.width, 0.0)
        return float(np.min(np.hypot(gap_x, gap_y)))


def in_view(rover: Rover, x: float, y: float) -> bool:
    local_x, local_y = rover.to_local(x, y)
    forward = local_x - CAMERA_X
    return 0.4 <= math.hypot(forward, local_y) <= 6.0 and abs(math.atan2(local_y, forward)) \
        <= HALF_FOV


def detect(rover: Rover, boxes: list[Box], rng: np.random.Generator,
           noise: float = 0.01) -> list[TargetDetection]:
    """What a camera-based detector reports: noisy when the box is whole in view, biased
    toward the visible part when the field of view clips it, nothing when its centre is out."""
    detections = []
    for box in boxes:
        if not in_view(rover, box.x, box.y):
            continue
        visible = [corner for corner in box.corners() if in_view(rover, *corner)]
        x, y = box.x, box.y
        if len(visible) < 4:
            x = 0.5 * (x + np.mean([c[0] for c in visible] or [x]))
            y = 0.5 * (y + np.mean([c[1] for c in visible] or [y]))
        local_x, local_y = rover.to_local(x, y)
        sigma = noise * max(1.0, math.hypot(local_x - CAMERA_X, local_y)) ** 2
        local_x += rng.normal(0.0, sigma)
        local_y += rng.normal(0.0, sigma)
        detections.append(TargetDetection((local_x, local_y, 0.5 * box.height),
                                          (box.length, box.width, box.height), 0.9, 500))
    return detections


def lane_seen(rover: Rover, left: float = 1.0, right: float = -1.0) -> Lane:
    """World rows y = left and y = right as border lines in the rover frame."""
    slope = -math.tan(rover.heading)
    cosine = math.cos(rover.heading)
    return Lane(Line(slope, (left - rover.y) / cosine), Line(slope, (right - rover.y) / cosine))


@dataclass
class Row:
    """A 1.5 m vine row along world x as the target_box scenario has it: the solid canopy
    wall 0.55 m from the centre line, the fitted borders at 0.5 m, shoots leaning in to 0.4 m
    (obstacle points), and optionally posts in the lane (obstacle points on a circle)."""

    canopy: float = 0.55
    border: float = 0.5
    posts: tuple[tuple[float, float, float], ...] = ()  # x, y, radius
    length: float = 20.0
    seed: int = 0
    shoots: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        along = np.arange(0.0, self.length, 0.15)
        self.shoots = np.vstack([np.column_stack((along, side * rng.uniform(0.4, 0.5, len(along))))
                                 for side in (1.0, -1.0)])

    def post_points(self) -> np.ndarray:
        angles = np.linspace(0.0, 2.0 * math.pi, 12, endpoint=False)
        return np.array([(x + r * math.cos(a), y + r * math.sin(a))
                         for x, y, r in self.posts for a in angles]).reshape(-1, 2)

    def seen(self, rover: Rover, boxes: list[Box]) -> RowCorridor:
        """Borders and the obstacle points in the camera's view, in the rover frame."""
        faces = [np.column_stack((np.linspace(b.x - 0.5 * b.length, b.x + 0.5 * b.length, 6),
                                  np.full(6, b.y - math.copysign(0.5 * b.width, b.y))))
                 for b in boxes]
        world = np.vstack([self.shoots, self.post_points(), *faces])
        points = np.array([rover.to_local(x, y) for x, y in world])
        visible = [in_view(rover, x, y) for x, y in world]
        return RowCorridor(lane_seen(rover, self.border, -self.border), points[visible])

    def plant_clearance(self, rover: Rover) -> float:
        """Gap between the footprint and the nearer canopy wall."""
        return float(np.min(self.canopy - np.abs(rover.footprint()[:, 1])))

    def post_clearance(self, rover: Rover) -> float:
        outline = rover.footprint()
        gaps = [np.min(np.hypot(outline[:, 0] - x, outline[:, 1] - y)) - r
                for x, y, r in self.posts]
        return float(min(gaps, default=math.inf))


@dataclass
class Run:
    outputs: list[ApproachOutput] = field(default_factory=list)
    poses: list[tuple[float, float, float]] = field(default_factory=list)
    clearances: list[float] = field(default_factory=list)
    hold_pose: tuple[float, float, float] | None = None
    plant_clearances: list[float] = field(default_factory=list)
    post_clearances: list[float] = field(default_factory=list)

    def states(self) -> list[ApproachState]:
        return [output.state for output in self.outputs]

    def time_in(self, state: ApproachState) -> float:
        return DT * sum(1 for s in self.states() if s is state)


def closed_loop(approach: TargetApproach, rover: Rover, boxes: list[Box], seconds: float,
                seed: int = 0, with_lane: bool = False, until_done: bool = True,
                idle_speed: float = ROW_SPEED, start_time: float = 0.0,
                row: Row | None = None) -> Run:
    """Row-follower stand-in while idle (straight at idle_speed), approach commands otherwise.

    With a row, every camera frame also gives the approach the row corridor it sees, and the
    run records the footprint's clearance to the canopy and to the posts while approaching.
    """
    rng = np.random.default_rng(seed)
    command = (idle_speed, 0.0)
    run = Run()
    for step in range(int(seconds / DT)):
        now = start_time + step * DT
        rover.step(command, DT)
        frame = step % CAMERA_EVERY == 0
        detections = detect(rover, boxes, rng) if frame else []
        lane = lane_seen(rover) if with_lane else None
        corridor = row.seen(rover, boxes) if row is not None and frame else None
        if row is not None:
            lane = lane_seen(rover, row.border, -row.border)
        output = approach.update(now, detections, command, DT, lane=lane, corridor=corridor)
        run.outputs.append(output)
        run.poses.append((rover.x, rover.y, rover.heading))
        run.clearances.extend(box.clearance(rover) for box in boxes)
        if row is not None and output.active:
            run.plant_clearances.append(row.plant_clearance(rover))
            run.post_clearances.append(row.post_clearance(rover))
        if output.state is ApproachState.HOLDING and run.hold_pose is None:
            run.hold_pose = (rover.x, rover.y, rover.heading)
        command = output.command if output.active else (idle_speed, 0.0)
        if until_done and output.state is ApproachState.DONE:
            break
    return run


def within_limits(command: tuple[float, float], config: TargetApproachConfig) -> bool:
    v, omega = command
    return (math.isfinite(v) and math.isfinite(omega)
            and 0.0 <= v <= config.maximum_linear_speed + 1e-12
            and abs(omega) <= config.maximum_angular_speed + 1e-12)


# ------------------------------------------------------------------------------ closed loop
def test_approach_from_a_lateral_offset_stops_beside_the_box_and_holds():
    config = TargetApproachConfig()
    approach = TargetApproach(config)
    rover = Rover(x=0.0, y=0.2)
    box = Box(3.0, -0.75)
    run = closed_loop(approach, rover, [box], seconds=40.0)
    states = run.states()
    assert ApproachState.APPROACHING in states and states[-1] is ApproachState.DONE
    # The rover does stop where it should (position measured once it has come to rest).
    goal = (box.x, box.y + config.stand_off)
    final_error = math.hypot(rover.x - goal[0], rover.y - goal[1])
    assert final_error <= 0.10, (rover, goal)
    assert abs(rover.heading) < math.radians(5.0)
    assert min(run.clearances) >= config.safety_margin
    assert run.time_in(ApproachState.HOLDING) >= config.dwell_time - DT
    holding = [o for o in run.outputs if o.state is ApproachState.HOLDING]
    assert all(o.command == (0.0, 0.0) for o in holding)
    assert all(within_limits(o.command, config) for o in run.outputs)
    # The last stretch was driven blind: the camera cannot see a box beside the rover.
    assert not in_view(rover, box.x, box.y)
    after = approach.update(100.0, [], (0.0, 0.0), DT)
    assert after.state is ApproachState.IDLE and after.command == (0.0, 0.0)


@pytest.mark.parametrize(("start_y", "box_y", "lag", "seed"), [
    (0.2, -0.75, 0.2, 1),
    (-0.2, -0.75, 0.1, 2),
    (0.0, 0.75, 0.25, 3),
    (0.3, 0.8, 0.15, 4),
])
def test_final_error_and_clearance_over_offsets_sides_and_lags(start_y, box_y, lag, seed):
    config = TargetApproachConfig()
    rover = Rover(y=start_y, lag=lag)
    box = Box(3.2, box_y)
    run = closed_loop(TargetApproach(config), rover, [box], seconds=40.0, seed=seed)
    assert run.states()[-1] is ApproachState.DONE
    side = 1.0 if box_y < 0 else -1.0  # auto: the rover stays on the lane side of the box
    goal = (box.x, box.y + side * config.stand_off)
    assert math.hypot(rover.x - goal[0], rover.y - goal[1]) <= 0.10
    assert min(run.clearances) >= config.safety_margin


def test_lateral_convergence_does_not_oscillate():
    config = TargetApproachConfig()
    rover = Rover(y=0.2)
    box = Box(3.0, -0.75)
    run = closed_loop(TargetApproach(config), rover, [box], seconds=40.0, seed=5)
    goal_y = box.y + config.stand_off
    approaching = [pose for pose, output in zip(run.poses, run.outputs, strict=True)
                   if output.state is ApproachState.APPROACHING]
    errors = np.array([pose[1] - goal_y for pose in approaching])
    # Starts 0.25 m to the left, never swings more than 3 cm past the goal line.
    assert errors[0] > 0.2 and errors.min() > -0.03
    omegas = np.array([o.command[1] for o in run.outputs if o.state is ApproachState.APPROACHING])
    assert np.count_nonzero(np.diff(np.sign(omegas[np.abs(omegas) > 0.02])) != 0) <= 2


def test_speed_slows_to_zero_with_limited_deceleration():
    config = TargetApproachConfig()
    run = closed_loop(TargetApproach(config), Rover(y=0.1), [Box(3.5, -0.75)], seconds=40.0)
    speeds = [o.command[0] for o in run.outputs if o.state is ApproachState.APPROACHING]
    changes = np.diff(speeds)
    assert changes.min() >= -2.0 * config.deceleration * DT - 1e-9
    assert changes.max() <= config.acceleration * DT + 1e-9
    assert speeds[-1] <= 0.1 and max(speeds) >= 0.9 * config.maximum_linear_speed


def test_husky_stand_off_widens_to_keep_the_margin():
    config = TargetApproachConfig(rover_length=HUSKY[0], rover_width=HUSKY[1],
                                  maximum_linear_speed=0.4, stand_off=0.7)
    rover = Rover(y=0.1, size=HUSKY)
    box = Box(3.5, -0.75)
    run = closed_loop(TargetApproach(config), rover, [box], seconds=40.0, seed=6)
    assert run.states()[-1] is ApproachState.DONE
    assert min(run.clearances) >= config.safety_margin
    assert rover.y - box.y > config.stand_off  # pushed out beyond the Jackal's stand-off


def test_lane_aligns_the_stop_heading_when_the_rover_starts_askew():
    config = TargetApproachConfig()
    box = Box(3.0, -0.75)
    askew = Rover(y=0.0, heading=math.radians(6.0))
    run = closed_loop(TargetApproach(config), askew, [box], seconds=40.0, with_lane=True)
    assert run.states()[-1] is ApproachState.DONE
    assert abs(askew.heading) < math.radians(2.0)
    assert math.hypot(askew.x - box.x, askew.y - (box.y + config.stand_off)) <= 0.10
    blind = Rover(y=0.0, heading=math.radians(6.0))
    closed_loop(TargetApproach(config), blind, [box], seconds=40.0)
    assert abs(blind.heading) > abs(askew.heading)  # without the lane it keeps its own idea


def test_along_row_offset_and_explicit_side():
    config = TargetApproachConfig(along_offset=0.3, stop_side="right", stand_off=0.8)
    box = Box(3.0, 0.9)
    rover = Rover(y=0.0)
    closed_loop(TargetApproach(config), rover, [box], seconds=40.0)
    assert math.hypot(rover.x - (box.x + 0.3), rover.y - (box.y - 0.8)) <= 0.10


# ---------------------------------------------------------------------- in the row corridor
# R of a Jackal, and the approach's own NMPC as the node builds it (a generous wall-time cap, so
# a busy moment of a shared CI machine cannot turn an optimum into the shifted plan).
MARGIN = 0.3
ROW_CONFIG = TargetApproachConfig(safety_margin=MARGIN, maximum_angular_speed=0.5)


@pytest.fixture(scope="module")
def shared_planner() -> NmpcController:
    return NmpcController(NmpcConfig(limits=VelocityLimits(0.0, 0.4, 0.5),
                                     safety_margin=MARGIN, max_wall_time=1.0))


@pytest.fixture
def planner(shared_planner: NmpcController) -> NmpcController:
    shared_planner.reset()
    return shared_planner


def stop_pose(box: Box, output: ApproachOutput) -> tuple[float, float]:
    """Where the approach said it would stop, in the world: beside the box, in the lane."""
    side = -1.0 if box.y > 0.0 else 1.0
    return box.x, box.y + side * output.stand_off


@pytest.mark.parametrize(("box_y", "start_y", "lag", "seed"), [
    (0.485, 0.0, 0.2, 11),
    (-0.485, 0.0, 0.15, 12),
    (0.485, 0.15, 0.2, 13),  # starts on the box's side of the lane
    (-0.485, 0.12, 0.25, 14),  # starts on the far side, toward the canopy it must not touch
])
def test_box_at_the_vine_foot_is_approached_off_the_plants_to_within_ten_centimetres(
        planner, box_y, start_y, lag, seed):
    """The target_box geometry: the nominal 0.7 m stand-off would put the footprint 0.12 m
    from the far canopy; the stop pose is centred instead, and the NMPC drives there."""
    approach = TargetApproach(ROW_CONFIG, planner)
    rover, box, row = Rover(y=start_y, lag=lag), Box(6.0, box_y), Row(seed=seed)
    run = closed_loop(approach, rover, [box], seconds=60.0, seed=seed, row=row)
    assert run.states()[-1] is ApproachState.DONE
    holding = next(o for o in run.outputs if o.state is ApproachState.HOLDING)
    assert holding.stop_pose == StopPose.INFEASIBLE
    assert holding.stand_off < ROW_CONFIG.stand_off
    goal = stop_pose(box, holding)
    assert math.hypot(rover.x - goal[0], rover.y - goal[1]) <= 0.10, (rover, goal)
    assert abs(rover.heading) < math.radians(5.0)
    # Never within 0.1 m of either canopy wall or the box while approaching and holding.
    assert min(run.plant_clearances) >= 0.1
    assert min(run.clearances) >= ROW_CONFIG.minimum_target_gap
    assert all(within_limits(o.command, ROW_CONFIG) for o in run.outputs)


def test_without_the_corridor_the_nominal_stop_pose_is_kept(planner):
    """No row view: the planner does not drive and the stand-off is the configured one."""
    approach = TargetApproach(ROW_CONFIG, planner)
    box = Box(3.0, -0.75)
    run = closed_loop(approach, Rover(y=0.0), [box], seconds=40.0)
    holding = next(o for o in run.outputs if o.state is ApproachState.HOLDING)
    assert holding.stop_pose == StopPose.NOMINAL
    assert holding.stand_off == pytest.approx(ROW_CONFIG.stand_off)


def test_a_post_in_the_path_stops_the_approach_short_of_it_and_hands_back(planner):
    """The post leaves the camera's view 0.65 m ahead; the approach keeps it in mind, stops
    rather than touch it, and gives the target up after blocked_timeout."""
    approach = TargetApproach(ROW_CONFIG, planner)
    box, row = Box(6.0, 0.485), Row(posts=((4.0, -0.15, 0.05),), seed=15)
    run = closed_loop(approach, Rover(y=0.0), [box], seconds=40.0, row=row, until_done=False)
    events = [o.event for o in run.outputs if o.event]
    assert events[:2] == ["started", "blocked"], events
    assert min(run.post_clearances) > 0.0
    blocked = next(i for i, o in enumerate(run.outputs) if o.event == "blocked")
    assert run.outputs[blocked].command == (0.0, 0.0)
    assert approach.visited  # not approached again when the row follower drives past


def test_stop_stand_off_keeps_clamps_or_centres():
    half_box, half_rover = 0.175, 0.215
    # A 2.5 m row: the nominal stand-off keeps both margins.
    assert stop_stand_off(0.7, half_box, half_rover, 0.3, 1.7, 0.1) == (0.7, StopPose.NOMINAL)
    # A far border close enough to cut into the nominal pose: clamped to keep the margin.
    stand_off, kind = stop_stand_off(0.7, half_box, half_rover, 0.3, 1.21, 0.1)
    assert kind is StopPose.CLAMPED and stand_off == pytest.approx(1.21 - half_rover - 0.3)
    # A wide box: pushed out beyond the nominal stand-off.
    stand_off, kind = stop_stand_off(0.7, 0.3, half_rover, 0.3, 2.0, 0.1)
    assert kind is StopPose.CLAMPED and stand_off == pytest.approx(0.3 + half_rover + 0.3)
    # The vine-foot box in a 1.5 m row: equal gaps to the box and the far border.
    stand_off, kind = stop_stand_off(0.7, half_box, half_rover, 0.3, 1.0, 0.1)
    assert kind is StopPose.INFEASIBLE
    assert stand_off - half_box - half_rover == pytest.approx(1.0 - stand_off - half_rover)
    # A lane that hardly fits the rover: never closer than the minimum gap to the target.
    stand_off, kind = stop_stand_off(0.7, half_box, half_rover, 0.3, 0.5, 0.1)
    assert kind is StopPose.INFEASIBLE and stand_off == pytest.approx(half_box + half_rover + 0.1)
    # No border seen: only widened to clear the target.
    assert stop_stand_off(0.3, half_box, half_rover, 0.2, None, 0.1)[1] is StopPose.CLAMPED


class StuckPlanner:
    """A planner that never moves the rover (an infeasible plan in every step)."""

    def step(self, *args, **kwargs):
        return dataclasses.make_dataclass("Result", ["command"])((0.0, 0.0))

    def reset(self) -> None:
        pass


class BrokenPlanner:
    """A planner that answers garbage or raises."""

    def __init__(self) -> None:
        self.calls = 0

    def step(self, *args, **kwargs):
        self.calls += 1
        if self.calls % 3 == 0:
            raise RuntimeError("solver crashed")
        value = (math.nan, math.inf) if self.calls % 3 == 1 else (5.0, -9.0)
        return dataclasses.make_dataclass("Result", ["command"])(value)

    def reset(self) -> None:
        pass


def test_a_planner_that_holds_the_rover_still_is_given_up_on():
    config = dataclasses.replace(ROW_CONFIG, blocked_timeout=2.0)
    approach = TargetApproach(config, StuckPlanner())
    run = closed_loop(approach, Rover(y=0.0), [Box(6.0, 0.485)], seconds=20.0, row=Row(),
                      until_done=False)
    blocked = [index for index, o in enumerate(run.outputs) if o.event == "blocked"]
    started = next(index for index, o in enumerate(run.outputs) if o.event == "started")
    assert blocked and (blocked[0] - started) * DT == pytest.approx(2.0, abs=0.5)
    assert approach.visited and run.outputs[blocked[0]].state is ApproachState.IDLE


def test_planner_garbage_and_malformed_corridors_still_give_commands_within_limits():
    approach = TargetApproach(ROW_CONFIG, BrokenPlanner())
    ahead = TargetDetection((3.0, 0.48, 0.15), (0.5, 0.35, 0.3), 0.9, 300)
    nan = math.nan
    corridors = [
        RowCorridor(Lane(Line(0.0, 0.5), Line(0.0, -0.5)), np.array([[1.0, nan], [2.0, 0.3]])),
        RowCorridor(Lane(Line(nan, 0.5), Line(0.0, -0.5))),
        RowCorridor(None, np.zeros((0, 2))),
        RowCorridor(Lane(Line(0.0, 0.5), Line(0.0, -0.5)), np.array([1.0, 2.0, 3.0])),
        None,
    ]
    for step in range(60):
        output = approach.update(step * DT, [ahead], (0.2, 0.0), DT,
                                 corridor=corridors[step % len(corridors)])
        assert within_limits(output.command, ROW_CONFIG)
        ahead = dataclasses.replace(ahead, position=(ahead.position[0] - 0.005, 0.48, 0.15))
    assert output.state is ApproachState.APPROACHING


def test_a_size_less_detection_does_not_shrink_the_target():
    """targets/point carries no size: it must not pull the box (and the stop pose) in."""
    approach = TargetApproach(ROW_CONFIG)
    boxed = TargetDetection((3.0, 0.6, 0.15), (0.5, 0.35, 0.3), 0.9, 300)
    point = TargetDetection((3.0, 0.6, 0.15), (0.0, 0.0, 0.0), 1.0, 0)
    corridor = RowCorridor(Lane(Line(0.0, 0.75), Line(0.0, -0.5)))
    first = approach.update(0.0, [boxed], (0.0, 0.0), DT, corridor=corridor)
    started = approach.update(DT, [boxed], (0.0, 0.0), DT)
    assert first.state is ApproachState.IDLE and started.state is ApproachState.APPROACHING
    for step in range(2, 12):
        output = approach.update(step * DT, [point], (0.0, 0.0), DT)
    assert output.stand_off == pytest.approx(started.stand_off)


# ------------------------------------------------------------------------ memory and aborts
def test_a_visited_box_is_not_approached_twice_but_the_next_one_is():
    config = TargetApproachConfig()
    approach = TargetApproach(config)
    rover = Rover(y=0.0)
    first, second = Box(3.0, -0.75), Box(7.5, 0.75)
    run = closed_loop(approach, rover, [first], seconds=40.0)
    assert run.states()[-1] is ApproachState.DONE
    first_id = next(o.target_id for o in run.outputs if o.state is ApproachState.HOLDING)
    # Back up 2.5 m so the first box is in full view again; the memory keeps it ignored.
    reverse = closed_loop(approach, rover, [first], seconds=8.0, idle_speed=-0.3,
                          until_done=False, start_time=100.0)
    assert in_view(rover, first.x, first.y)
    assert all(s is ApproachState.IDLE for s in reverse.states())
    assert approach.visited
    onward = closed_loop(approach, rover, [first, second], seconds=60.0, start_time=200.0)
    served = {o.target_id for o in onward.outputs if o.state is ApproachState.HOLDING}
    assert served and first_id not in served
    assert math.hypot(rover.x - second.x, rover.y - (second.y - config.stand_off)) <= 0.10


def test_a_box_that_disappears_early_aborts_to_idle():
    config = TargetApproachConfig()
    approach = TargetApproach(config)
    rover = Rover(y=0.0)
    box = Box(4.0, -0.75)
    run = closed_loop(approach, rover, [box], seconds=0.6, until_done=False)
    assert run.states()[-1] is ApproachState.APPROACHING
    gone = closed_loop(approach, rover, [], seconds=3.0, until_done=False, start_time=0.6)
    lost = [index for index, o in enumerate(gone.outputs) if o.event == "lost"]
    assert lost and lost[0] * DT <= config.lost_timeout + 2 * DT
    assert gone.outputs[lost[0]].state is ApproachState.IDLE
    assert gone.outputs[lost[0]].command == (0.0, 0.0)
    assert gone.outputs[lost[0]].target_id == run.outputs[-1].target_id


def test_detection_gaps_shorter_than_the_timeout_are_tolerated():
    approach = TargetApproach()
    rover = Rover(y=0.0)
    box = Box(4.0, -0.75)
    closed_loop(approach, rover, [box], seconds=0.6, until_done=False)
    closed_loop(approach, rover, [], seconds=0.6, until_done=False, start_time=0.6)
    assert approach.state is ApproachState.APPROACHING
    run = closed_loop(approach, rover, [box], seconds=40.0, start_time=1.2)
    assert run.states()[-1] is ApproachState.DONE


def test_targets_behind_too_far_or_seen_once_do_not_trigger():
    approach = TargetApproach()
    far = TargetDetection((6.0, -0.75, 0.15), (0.5, 0.35, 0.3), 0.9, 300)
    behind = TargetDetection((-1.0, -0.75, 0.15), (0.5, 0.35, 0.3), 0.9, 300)
    alongside = TargetDetection((0.4, -0.75, 0.15), (0.5, 0.35, 0.3), 0.9, 300)
    for step in range(10):
        output = approach.update(step * DT, [far, behind, alongside], (0.0, 0.0), DT)
        assert output.state is ApproachState.IDLE
    ahead = TargetDetection((3.0, -0.75, 0.15), (0.5, 0.35, 0.3), 0.9, 300)
    assert approach.update(1.0, [ahead], (0.0, 0.0), DT).state is ApproachState.IDLE
    # A single frame is not enough, and a stale candidate is forgotten after lost_timeout.
    assert approach.update(5.0, [ahead], (0.0, 0.0), DT).state is ApproachState.IDLE
    started = approach.update(5.1, [ahead], (0.0, 0.0), DT)
    assert started.state is ApproachState.APPROACHING and started.event == "started"


def test_low_confidence_detections_are_ignored():
    approach = TargetApproach(TargetApproachConfig(minimum_confidence=0.5))
    weak = TargetDetection((3.0, -0.75, 0.15), (0.5, 0.35, 0.3), 0.4, 300)
    for step in range(10):
        assert approach.update(step * DT, [weak], (0.0, 0.0), DT).state is ApproachState.IDLE


def test_nan_inputs_are_ignored_safely():
    config = TargetApproachConfig()
    approach = TargetApproach(config)
    nan = float("nan")
    broken = [
        TargetDetection((nan, -0.75, 0.15), (0.5, 0.35, 0.3), 0.9, 300),
        TargetDetection((3.0, -0.75, 0.15), (nan, 0.35, 0.3), 0.9, 300),
        TargetDetection((3.0, -0.75, 0.15), (0.5, 0.35, 0.3), nan, 300),
        TargetDetection((math.inf, 0.0, 0.0), (0.5, 0.35, 0.3), 0.9, 300),
    ]
    for step in range(10):
        output = approach.update(step * DT, broken, (nan, nan), nan)
        assert output.state is ApproachState.IDLE and within_limits(output.command, config)
    good = TargetDetection((3.0, -0.75, 0.15), (0.5, 0.35, 0.3), 0.9, 300)
    for step in range(10, 40):
        output = approach.update(step * DT, [*broken, good], (nan, 0.1), DT)
        assert within_limits(output.command, config)
        good = dataclasses.replace(good, position=(good.position[0] - 0.01, -0.75, 0.15))
    assert output.state is ApproachState.APPROACHING
    assert all(math.isfinite(v) for v in (*output.goal, output.distance_to_goal))
    output = approach.update(nan, [good], (0.1, nan), None)
    assert within_limits(output.command, config) and math.isfinite(output.distance_to_goal)


# ------------------------------------------------------------------------------ properties
def odd_floats(low: float, high: float):
    """Ordinary values mixed with the NaN and infinities a broken upstream might send."""
    return st.one_of(st.floats(low, high), st.sampled_from([math.nan, math.inf, -math.inf]))


detection_strategy = st.builds(
    TargetDetection,
    position=st.tuples(odd_floats(-10, 10), odd_floats(-5, 5), st.just(0.15)),
    size=st.tuples(st.floats(0.0, 3.0), st.floats(0.0, 3.0), st.floats(0.0, 1.0)),
    confidence=odd_floats(0.0, 1.0),
    point_count=st.integers(0, 1000),
)
step_strategy = st.tuples(
    st.lists(detection_strategy, max_size=3),
    st.tuples(odd_floats(-3, 3), odd_floats(-5, 5)),
    st.one_of(st.none(), odd_floats(-0.2, 0.5)),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(step_strategy, min_size=1, max_size=60))
def test_commands_are_always_finite_and_within_limits(steps):
    config = TargetApproachConfig()
    approach = TargetApproach(config)
    for index, (detections, applied, dt) in enumerate(steps):
        output = approach.update(index * DT, detections, applied, dt)
        assert within_limits(output.command, config)
        if output.goal is not None:
            assert all(math.isfinite(v) for v in (*output.goal, output.distance_to_goal))
        assert output.state in tuple(ApproachState)


def test_cancel_and_reset():
    approach = TargetApproach()
    ahead = TargetDetection((3.0, -0.75, 0.15), (0.5, 0.35, 0.3), 0.9, 300)
    approach.update(0.0, [ahead], (0.0, 0.0), DT)
    assert approach.update(0.1, [ahead], (0.0, 0.0), DT).state is ApproachState.APPROACHING
    cancelled = approach.cancel()
    assert cancelled.state is ApproachState.IDLE and cancelled.event == "cancelled"
    assert approach.visited == ()
    run = closed_loop(approach, Rover(), [Box(3.0, -0.75)], seconds=40.0, start_time=1.0)
    assert run.states()[-1] is ApproachState.DONE and len(approach.visited) == 1
    approach.reset()
    assert approach.visited == () and approach.state is ApproachState.IDLE


# ----------------------------------------------------------------------------------- config
@pytest.mark.parametrize(("field_name", "value"), [
    ("stand_off", 0.3),
    ("stop_side", "middle"),
    ("maximum_linear_speed", 0.0),
    ("lateral_gain", 10.0),
    ("view_half_angle_deg", 95.0),
    ("confirmations", 0),
    ("dwell_time", -1.0),
    ("creep_speed", 1.0),
    ("minimum_target_x", 5.0),
    ("detection_noise", float("nan")),
    ("stand_off_gain", 0.0),
    ("command_delay", -0.1),
    ("pursuit_distance", 0.0),
    ("blocked_timeout", 0.0),
])
def test_config_validation_names_the_bad_field(field_name, value):
    config = dataclasses.replace(TargetApproachConfig(), **{field_name: value})
    with pytest.raises(ValueError, match=field_name):
        config.validate()


# ------------------------------------------------------------------------ measured motion
def _approach_on_a_slipping_drive(measured: bool, executed: float = 0.8) -> tuple[Rover, Box]:
    """The wheels give `executed` of every command (soft ground, a guard that brakes, a
    drive's acceleration limit): the commands over-count the motion, odometry does not."""
    config = TargetApproachConfig()
    approach = TargetApproach(config)
    rover = Rover(x=0.0, y=0.2)
    box = Box(3.0, -0.75)
    rng = np.random.default_rng(7)
    command = (ROW_SPEED, 0.0)
    for step in range(int(40.0 / DT)):
        before = (rover.x, rover.y, rover.heading)
        rover.step((executed * command[0], executed * command[1]), DT)
        local = rover_motion(before, rover)
        detections = detect(rover, [box], rng) if step % CAMERA_EVERY == 0 else []
        output = approach.update(step * DT, detections, command, DT,
                                 measured_motion=local if measured else None)
        command = output.command if output.active else (ROW_SPEED, 0.0)
        if output.state is ApproachState.DONE:
            break
    return rover, box


def rover_motion(before: tuple[float, float, float], rover: Rover) -> tuple[float, float, float]:
    """The rover's pose now in its frame at `before`, what wheel odometry integrates."""
    dx, dy = rover.x - before[0], rover.y - before[1]
    cosine, sine = math.cos(before[2]), math.sin(before[2])
    return (cosine * dx + sine * dy, -sine * dx + cosine * dy, rover.heading - before[2])


def test_measured_motion_keeps_the_blind_stretch_true_where_the_commands_over_count_it():
    config = TargetApproachConfig()
    errors = {}
    for measured in (False, True):
        rover, box = _approach_on_a_slipping_drive(measured)
        goal = (box.x, box.y + config.stand_off)
        errors[measured] = math.hypot(rover.x - goal[0], rover.y - goal[1])
    # The command model believes the rover came further than it did and stops short.
    assert errors[False] > 0.08, errors
    assert errors[True] <= 0.04, errors


def test_non_finite_measured_motion_falls_back_to_the_command_model():
    approach = TargetApproach(TargetApproachConfig())
    box = Box(3.0, -0.75)
    rover = Rover()
    for step in range(10):
        output = approach.update(step * DT, detect(rover, [box], np.random.default_rng(step)),
                                 (ROW_SPEED, 0.0), DT,
                                 measured_motion=(math.nan, 0.0, 0.0))
        assert all(math.isfinite(value) for value in output.command)
