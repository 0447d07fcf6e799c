"""People walking timed paths: the dynamic obstacle a vineyard rover must stop for.

A worker stepping out of the canopy into the lane is the case the obstacle stop exists for.
Each person is a simple body (legs, torso with arms, head) in clothing colours, a moving mesh
the sensors see at its current pose, and an oriented box the rover collides with; the ground
truth keeps the smallest clearance between the rover's footprint and each person.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from vineyard_nav.sim.centerline import Polyline
from vineyard_nav.sim.collision import Shape
from vineyard_nav.sim.dynamic import MovingMesh
from vineyard_nav.sim.meshes import (
    Material,
    MeshBuilder,
    box_template,
    ellipsoid_template,
    instance,
    rotation_z,
    vary_colour,
)
from vineyard_nav.sim.scenario_sections import PersonSettings, parse_colour
from vineyard_nav.sim.terrain import Terrain

BOX = box_template()
HEAD = ellipsoid_template(6, 10)
SKIN_COLOUR = (196, 156, 128)
# Body proportions as shares of the height (legs to the hip, torso to the shoulders).
HIP = 0.47
SHOULDER = 0.82
NECK = 0.84


def person_mesh(settings: PersonSettings, object_number: int,
                rng: np.random.Generator) -> MeshBuilder:
    """The body in its own frame: feet centre at the origin, facing +x, z up."""
    width, depth, height = settings.size
    trousers, shirt = parse_colour(settings.trousers_colour), parse_colour(settings.colour)
    arm = 0.125 * width
    torso = width - 2.0 * arm
    leg = 0.42 * torso
    hip, shoulder = HIP * height, SHOULDER * height
    boxes = [  # (centre, size, colour)
        ((0.0, 0.5 * torso - 0.5 * leg, 0.5 * hip), (0.6 * depth, leg, hip), trousers),
        ((0.0, -0.5 * torso + 0.5 * leg, 0.5 * hip), (0.6 * depth, leg, hip), trousers),
        ((0.0, 0.0, 0.5 * (hip + shoulder)), (depth, torso, shoulder - hip), shirt),
        ((0.0, 0.5 * (torso + arm), 0.5 * (hip + shoulder) + 0.02 * height),
         (0.5 * depth, arm, shoulder - hip), shirt),
        ((0.0, -0.5 * (torso + arm), 0.5 * (hip + shoulder) + 0.02 * height),
         (0.5 * depth, arm, shoulder - hip), shirt),
    ]
    builder = MeshBuilder()
    for centre, size, colour in boxes:
        vertices, triangles = instance(BOX, np.array([size]), rotation_z(np.zeros(1)),
                                       np.array([centre]))
        builder.add(vertices, triangles, Material.PERSON,
                    vary_colour(colour, len(triangles), 0.06, rng), object_number)
    head_half_height = 0.5 * (1.0 - NECK) * height
    vertices, triangles = instance(
        HEAD, np.array([[0.45 * depth, 0.22 * width, head_half_height]]),
        rotation_z(np.zeros(1)), np.array([[0.0, 0.0, height - head_half_height]]))
    builder.add(vertices, triangles, Material.PERSON,
                vary_colour(SKIN_COLOUR, len(triangles), 0.04, rng), object_number)
    return builder


@dataclass(frozen=True, eq=False)
class TimedPath:
    """Piecewise-linear walk through world points: at points[i] from arrive[i] to depart[i]."""

    points: np.ndarray
    arrive: np.ndarray
    depart: np.ndarray

    def position(self, elapsed: float) -> tuple[float, float, float]:
        """(x, y, heading) `elapsed` seconds after the trigger; a person faces the way they
        walk, keeps facing it while standing, and faces the first leg before setting off."""
        knots = np.ravel(np.column_stack([self.arrive, self.depart]))
        xs = np.repeat(self.points[:, 0], 2)
        ys = np.repeat(self.points[:, 1], 2)
        x, y = float(np.interp(elapsed, knots, xs)), float(np.interp(elapsed, knots, ys))
        legs = np.diff(self.points, axis=0)
        headings = np.arctan2(legs[:, 1], legs[:, 0]) if len(legs) else np.zeros(0)
        moving = np.hypot(legs[:, 0], legs[:, 1]) > 1e-9 if len(legs) else np.zeros(0, bool)
        heading = float(headings[moving][0]) if moving.any() else 0.0
        for leg in np.flatnonzero(moving):
            if elapsed > self.depart[leg]:
                heading = float(headings[leg])
        return x, y, heading


def timed_path(settings: PersonSettings, centre: Polyline) -> TimedPath:
    along = np.array([waypoint.along for waypoint in settings.path])
    lateral = np.array([waypoint.lateral for waypoint in settings.path])
    points = centre.point_at(along) + lateral[:, None] * centre.normal_at(along)
    arrive = np.array([waypoint.time for waypoint in settings.path])
    depart = arrive + np.array([waypoint.wait for waypoint in settings.path])
    return TimedPath(np.reshape(points, (-1, 2)), arrive, depart)


class Person:
    """One walking person: path, trigger, current pose and the mesh the sensors see."""

    def __init__(self, settings: PersonSettings, path: TimedPath, mesh: MovingMesh,
                 terrain: Terrain) -> None:
        self.settings = settings
        self.path = path
        self.mesh = mesh
        self.terrain = terrain
        self.triggered_at: float | None = None
        if settings.trigger_along is None:
            self.triggered_at = settings.trigger_time or 0.0
        self.x = self.y = self.heading = 0.0
        self.move_to(0.0)

    @property
    def object_id(self) -> str:
        return self.settings.id

    @property
    def half_extents(self) -> tuple[float, float]:
        """Half depth (along its heading) and half width of its plan-view box."""
        return 0.5 * self.settings.size[1], 0.5 * self.settings.size[0]

    def update(self, time: float, progress: float | None) -> None:
        """Trigger on the rover's progress or the clock, then stand where the path says."""
        trigger_along = self.settings.trigger_along
        if self.triggered_at is None and progress is not None and progress >= trigger_along:
            self.triggered_at = time
        elapsed = 0.0 if self.triggered_at is None else max(0.0, time - self.triggered_at)
        self.move_to(elapsed)

    def move_to(self, elapsed: float) -> None:
        self.x, self.y, self.heading = self.path.position(elapsed)
        z = float(self.terrain.height(self.x, self.y))
        cos_h, sin_h = math.cos(self.heading), math.sin(self.heading)
        self.mesh.set_pose(np.array([[cos_h, -sin_h, 0.0, self.x], [sin_h, cos_h, 0.0, self.y],
                                     [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]]))


def _rectangle_corners(x: float, y: float, yaw: float, half: tuple[float, float]) -> np.ndarray:
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * np.asarray(half)
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    return local @ np.array([[cos_yaw, sin_yaw], [-sin_yaw, cos_yaw]]) + (x, y)


def _points_to_rectangle(points: np.ndarray, x: float, y: float, yaw: float,
                         half: tuple[float, float]) -> np.ndarray:
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    relative = points - (x, y)
    local = np.abs(relative @ np.array([[cos_yaw, -sin_yaw], [sin_yaw, cos_yaw]]))
    outside = np.maximum(local - np.asarray(half), 0.0)
    return np.hypot(outside[:, 0], outside[:, 1])


def rectangle_distance(first: tuple[float, float, float, tuple[float, float]],
                       second: tuple[float, float, float, tuple[float, float]]) -> float:
    """Plan-view gap between two oriented rectangles (x, y, yaw, half extents); 0 when they
    touch or overlap. Apart, the closest pair always involves a corner of one of them."""
    corners_first = _rectangle_corners(*first)
    corners_second = _rectangle_corners(*second)
    if _overlap(corners_first, corners_second):
        return 0.0
    return float(min(_points_to_rectangle(corners_first, *second).min(),
                     _points_to_rectangle(corners_second, *first).min()))


def _overlap(first: np.ndarray, second: np.ndarray) -> bool:
    """Separating-axis test over the edge normals of both rectangles."""
    for corners in (first, second):
        for edge in (corners[1] - corners[0], corners[2] - corners[1]):
            axis = np.array([-edge[1], edge[0]])
            a, b = first @ axis, second @ axis
            if a.max() < b.min() or b.max() < a.min():
                return False
    return True


class People:
    """Everyone in the world: moved on the simulation clock, collided with by the rover, and
    the smallest rover clearance to each kept as ground truth."""

    def __init__(self, persons: list[Person] | None = None) -> None:
        self.persons = list(persons or [])
        self.min_clearance: dict[str, float] = {p.object_id: math.inf for p in self.persons}

    def __len__(self) -> int:
        return len(self.persons)

    def __bool__(self) -> bool:
        return bool(self.persons)

    @property
    def meshes(self) -> list[MovingMesh]:
        return [person.mesh for person in self.persons]

    @property
    def waiting_for_progress(self) -> bool:
        return any(p.triggered_at is None for p in self.persons)

    def update(self, time: float, progress: float | None = None) -> None:
        for person in self.persons:
            person.update(time, progress)

    def person(self, object_id: str) -> Person:
        for person in self.persons:
            if person.object_id == object_id:
                return person
        raise KeyError(object_id)

    def hits(self, x: float, y: float, yaw: float, half_length: float,
             half_width: float) -> list[Shape]:
        """The people the footprint rectangle touches at their current poses."""
        return [Shape(p.object_id, "person") for p in self.persons
                if self.clearance(p, x, y, yaw, half_length, half_width) <= 0.0]

    def clearance(self, person: Person, x: float, y: float, yaw: float, half_length: float,
                  half_width: float) -> float:
        return rectangle_distance((x, y, yaw, (half_length, half_width)),
                                  (person.x, person.y, person.heading, person.half_extents))

    def record_clearance(self, x: float, y: float, yaw: float, half_length: float,
                         half_width: float) -> None:
        for person in self.persons:
            gap = self.clearance(person, x, y, yaw, half_length, half_width)
            self.min_clearance[person.object_id] = min(self.min_clearance[person.object_id],
                                                       gap)

    def record_contact(self, object_ids: Iterable[str]) -> None:
        for object_id in object_ids:
            self.min_clearance[object_id] = 0.0


def add_people(object_names: list[str], settings: tuple[PersonSettings, ...], centre: Polyline,
               terrain: Terrain, rng: np.random.Generator) -> People:
    persons = []
    for person in settings:
        object_number = len(object_names)
        object_names.append(person.id)
        mesh = MovingMesh(person_mesh(person, object_number, rng))
        persons.append(Person(person, timed_path(person, centre), mesh, terrain))
    return People(persons)
