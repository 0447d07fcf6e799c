"""Unicycle rover on the vineyard terrain: limits, actuator lag, command timeout, collisions.

This is the plant the controllers are tested against, so it reproduces what a real Clearpath
base does to a command: clips it to the platform limits, follows it with a lag and bounded
acceleration, and stops on its own when commands stop arriving (twist_mux's 0.5 s timeout).
The 3D base pose comes from the terrain under the footprint so the camera sees a tilted world.

base_link sits on the ground under the rover's centre (z = 0 at the contact plane), so a
CameraMount's z is the camera height above the ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from vineyard_nav.core.transforms import CameraMount, camera_to_base_matrix
from vineyard_nav.sim.collision import CollisionShapes, Shape
from vineyard_nav.sim.terrain import Terrain
from vineyard_nav.sim.world import Pose2D, VineyardWorld

MAX_SUBSTEP = 0.01


class MovingObstacles(Protocol):
    def hits(self, x: float, y: float, yaw: float, half_length: float,
             half_width: float) -> list[Shape]: ...


@dataclass(frozen=True)
class RoverSpec:
    """Platform limits and geometry. Footprint and top speeds are Clearpath's published
    figures; accelerations and lags are plausible choices (not vendor numbers) that make the
    response visibly non-ideal at the paper's 0.4-0.5 m/s."""

    name: str
    length: float
    width: float
    max_speed: float
    max_yaw_rate: float
    max_acceleration: float
    max_yaw_acceleration: float
    time_constant: float
    command_timeout: float
    camera_mount: CameraMount

    def __post_init__(self) -> None:
        if min(self.length, self.width, self.max_speed, self.max_yaw_rate) <= 0.0:
            raise ValueError("rover size and speed limits must be positive")
        if min(self.max_acceleration, self.max_yaw_acceleration, self.command_timeout) <= 0.0:
            raise ValueError("rover acceleration limits and command timeout must be positive")
        if self.time_constant < 0.0:
            raise ValueError("rover time_constant must be >= 0")


# Jackal: a D455 on a short mast at the front of the top plate, level. At 0.45 m a level
# camera's 58-degree vertical FOV meets the ground 0.81 m ahead and keeps the horizon in the
# middle of the image, so far canopy (which carries the row direction) fills the upper half;
# it also matches the perception code's default CameraMount.
JACKAL = RoverSpec(
    name="jackal",
    length=0.508,
    width=0.430,
    max_speed=2.0,
    max_yaw_rate=4.0,
    max_acceleration=1.5,
    max_yaw_acceleration=4.0,
    time_constant=0.1,
    command_timeout=0.5,
    camera_mount=CameraMount(x=0.20, y=0.0, z=0.45, roll=0.0, pitch=0.0, yaw=0.0),
)

# Husky: camera on the front of the top rail at 0.60 m, pitched down 6 degrees. Its nose
# reaches 0.5 m ahead of the centre; level, the ground would only appear 1.4 m ahead of the
# centre, pitched it appears at 1.2 m, so low obstacles are seen before the bumper reaches them.
HUSKY = RoverSpec(
    name="husky",
    length=0.990,
    width=0.670,
    max_speed=1.0,
    max_yaw_rate=1.0,
    max_acceleration=1.0,
    max_yaw_acceleration=2.0,
    time_constant=0.2,
    command_timeout=0.5,
    camera_mount=CameraMount(x=0.35, y=0.0, z=0.60, roll=0.0, pitch=math.radians(6.0), yaw=0.0),
)

def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, float(value)))


PRESETS = {"jackal": JACKAL, "husky": HUSKY}


def rover_spec(name: str) -> RoverSpec:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown rover {name!r}; known: {sorted(PRESETS)}") from None


@dataclass(frozen=True)
class RoverState:
    """Full state after a step; x, y, yaw are the planar pose, z, roll, pitch from terrain."""

    time: float
    x: float
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    v: float
    omega: float
    collision: bool = False
    hits: tuple[Shape, ...] = ()


LOG_DTYPE = np.dtype(
    [("time", "f8"), ("x", "f8"), ("y", "f8"), ("yaw", "f8"), ("v", "f8"), ("omega", "f8"),
     ("collision", "?")]
)


@dataclass
class _Command:
    v: float = 0.0
    omega: float = 0.0
    time: float = -math.inf


@dataclass
class Rover:
    """Kinematic rover; construct with `Rover.in_world(world)` for a scenario run."""

    spec: RoverSpec = JACKAL
    terrain: Terrain = field(default_factory=Terrain.flat)
    obstacles: CollisionShapes | None = None
    stop_on_collision: bool = True
    # Obstacles that move (people), checked at their current pose: anything with the
    # footprint query of CollisionShapes.hits.
    moving_obstacles: MovingObstacles | None = None
    state: RoverState = field(init=False)
    log: list[tuple] = field(init=False, default_factory=list)
    collided_with: set[str] = field(init=False, default_factory=set)
    # True mean body velocities (m/s, rad/s) over the last step: what the wheels turned.
    mean_velocity: tuple[float, float] = field(init=False, default=(0.0, 0.0))
    _command: _Command = field(init=False, default_factory=_Command)

    def __post_init__(self) -> None:
        self.reset(Pose2D(0.0, 0.0, 0.0))

    @classmethod
    def in_world(
        cls, world: VineyardWorld, spec: RoverSpec | None = None, pose: Pose2D | None = None
    ) -> Rover:
        """A rover of the scenario's type at the scenario's start pose."""
        rover = cls(spec or rover_spec(world.scenario.rover), world.terrain, world.collision,
                    moving_obstacles=world.people or None)
        rover.reset(pose or world.start_pose())
        return rover

    def reset(self, pose: Pose2D, time: float = 0.0) -> None:
        self._command = _Command()
        self.log.clear()
        self.collided_with.clear()
        self.mean_velocity = (0.0, 0.0)
        hits = self.footprint_hits(pose.x, pose.y, pose.yaw)
        self.state = self._posed(time, pose.x, pose.y, pose.yaw, 0.0, 0.0, hits)
        self._record(self.state)

    def step(
        self,
        command_v: float | None,
        command_omega: float | None,
        dt: float,
        now: float,
        command_time: float | None = None,
    ) -> RoverState:
        """Advance from now - dt to now.

        A non-None command is a fresh command received at command_time (default: now); None
        means no new command this step. The last command is followed until it is older than
        the platform's command timeout, after which the rover brakes to a stop.
        """
        if dt <= 0.0:
            raise ValueError("dt must be positive")
        spec = self.spec
        if command_v is not None or command_omega is not None:
            self._command = _Command(
                _clamp(command_v or 0.0, spec.max_speed),
                _clamp(command_omega or 0.0, spec.max_yaw_rate),
                now if command_time is None else command_time,
            )
        state = self.state
        x, y, yaw, v, omega = state.x, state.y, state.yaw, state.v, state.omega
        ground_factor = math.cos(state.pitch)
        hits: list[Shape] = []
        travelled = turned = 0.0
        steps = max(1, math.ceil(dt / MAX_SUBSTEP - 1e-9))
        h = dt / steps
        for index in range(steps):
            time = now - dt + (index + 1) * h
            fresh = time - self._command.time <= spec.command_timeout
            target_v = self._command.v if fresh else 0.0
            target_omega = self._command.omega if fresh else 0.0
            v = self._follow(v, target_v, spec.max_acceleration, h)
            omega = self._follow(omega, target_omega, spec.max_yaw_acceleration, h)
            heading = yaw + 0.5 * omega * h
            new_x = x + v * ground_factor * h * math.cos(heading)
            new_y = y + v * ground_factor * h * math.sin(heading)
            new_yaw = math.remainder(yaw + omega * h, 2.0 * math.pi)
            step_hits = self.footprint_hits(new_x, new_y, new_yaw)
            if step_hits:
                hits = step_hits
                if self.stop_on_collision:
                    v = omega = 0.0
                    continue
            x, y, yaw = new_x, new_y, new_yaw
            travelled += v * h
            turned += omega * h
        self.mean_velocity = (travelled / dt, turned / dt)
        self.collided_with.update(shape.object_id for shape in hits)
        self.state = self._posed(now, x, y, yaw, v, omega, hits)
        self._record(self.state)
        return self.state

    def footprint_hits(self, x: float, y: float, yaw: float) -> list[Shape]:
        half_length, half_width = 0.5 * self.spec.length, 0.5 * self.spec.width
        hits = []
        if self.obstacles is not None and len(self.obstacles):
            hits = self.obstacles.hits(x, y, yaw, half_length, half_width)
        if self.moving_obstacles is not None:
            hits += self.moving_obstacles.hits(x, y, yaw, half_length, half_width)
        return hits

    def base_to_world(self) -> np.ndarray:
        """4x4 pose of base_link in the world, including terrain roll and pitch."""
        s = self.state
        return camera_to_base_matrix(s.x, s.y, s.z, s.roll, s.pitch, s.yaw, optical=False)

    def log_array(self) -> np.ndarray:
        """Ground-truth log as a structured array (time, x, y, yaw, v, omega, collision)."""
        return np.array(self.log, dtype=LOG_DTYPE)

    def _follow(self, value: float, target: float, limit: float, h: float) -> float:
        """First-order lag toward the target with its rate clipped to the acceleration limit."""
        tau = self.spec.time_constant
        blend = 1.0 if tau <= 0.0 else 1.0 - math.exp(-h / tau)
        change = _clamp((target - value) * blend, limit * h)
        return value + change

    def _posed(
        self, time: float, x: float, y: float, yaw: float, v: float, omega: float,
        hits: list[Shape],
    ) -> RoverState:
        z, roll, pitch = self.terrain.base_pose(x, y, yaw, self.spec.length, self.spec.width)
        return RoverState(time, x, y, z, roll, pitch, yaw, v, omega, bool(hits), tuple(hits))

    def _record(self, state: RoverState) -> None:
        self.log.append((state.time, state.x, state.y, state.yaw, state.v, state.omega,
                         state.collision))
