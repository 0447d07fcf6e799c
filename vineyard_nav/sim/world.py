"""The procedural vineyard: meshes in one ray-casting scene plus its ground truth.

The world is built once per scenario (a few hundred ms) and then only queried: sensors cast
rays into it, the rover asks for ground height and collisions, and the evaluator asks where
the row centre is. Keeping all of that in one object guarantees the sensors, the rover and the
metrics agree on the same geometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.geometry import LaneMode
from vineyard_nav.sim.centerline import Polyline, centre_line
from vineyard_nav.sim.collision import CollisionShapes
from vineyard_nav.sim.dynamic import DynamicScene
from vineyard_nav.sim.ground import add_grass, add_ground, add_weeds
from vineyard_nav.sim.meshes import MeshBuilder
from vineyard_nav.sim.objects import PlacedObject, add_obstacle, add_target
from vineyard_nav.sim.people import People, add_people
from vineyard_nav.sim.plants import Plant, add_pergola, add_plants, add_posts
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.scene import HitTags, RayHits, TaggedScene
from vineyard_nav.sim.terrain import Terrain

HEADLAND = 4.0
SIDE_MARGIN = 1.5
STREAMS = ("terrain", "plants", "posts", "pergola", "ground", "grass", "weeds", "objects",
           "people")


@dataclass(frozen=True)
class Pose2D:
    x: float
    y: float
    yaw: float


class VineyardWorld:
    """Geometry, ray casting and ground truth of one scenario (construct with `build`)."""

    def __init__(
        self,
        scenario: Scenario,
        terrain: Terrain,
        centre: Polyline,
        rows: dict[int, Polyline],
        plants: tuple[Plant, ...],
        obstacles: tuple[PlacedObject, ...],
        targets: tuple[PlacedObject, ...],
        collision: CollisionShapes,
        builders: dict[str, MeshBuilder],
        object_names: tuple[str, ...],
        people: People | None = None,
    ) -> None:
        self.scenario = scenario
        self.terrain = terrain
        self.centre_line = centre
        self.row_lines = rows
        self.plants = plants
        self.obstacles = obstacles
        self.targets = targets
        self.collision = collision
        self.object_names = object_names
        self.scene = TaggedScene(builders)
        self.people = people or People()
        # Sensors cast into the static scene plus whoever walks through it.
        self.caster = DynamicScene(self.scene, self.people.meshes)

    @classmethod
    def build(cls, scenario: Scenario | None = None) -> VineyardWorld:
        """Generate the world. Each part draws from its own random stream spawned from
        scenario.seed, so turning grass on or adding a target does not move a single vine."""
        scenario = scenario or Scenario()
        streams = dict(
            zip(STREAMS, (np.random.default_rng(seed) for seed in
                          np.random.SeedSequence(scenario.seed).spawn(len(STREAMS))), strict=True)
        )
        row = scenario.row
        terrain = Terrain.from_settings(scenario.terrain, streams["terrain"])
        centre = centre_line(row.shape, row.length, row.arc_radius, row.s_curve_amplitude)
        rows = {}
        for k in range(1, row.rows_per_side + 1):
            lateral = (k - 0.5) * row.spacing
            rows[k] = centre.offset(lateral)
            rows[-k] = centre.offset(-lateral)
        names: list[str] = []
        builders = {name: MeshBuilder() for name in
                    ("ground", "grass", "plants", "posts", "pergola", "objects")}
        bounds = _ground_bounds(centre, rows, row.length, scenario.start.along)
        add_ground(builders["ground"], names, terrain, bounds, scenario.terrain.resolution,
                   scenario.grass.density > 0, streams["ground"])
        add_grass(builders["grass"], names, terrain, bounds, scenario.grass, streams["grass"])
        add_weeds(builders["grass"], names, terrain, centre, row.length, row.spacing,
                  scenario.grass, streams["weeds"])
        vines = add_plants(builders["plants"], names, rows, centre, row.length, scenario.plants,
                           scenario.pergola, terrain, streams["plants"])
        post_circles = add_posts(builders["posts"], names, rows, centre, row.length,
                                 scenario.plants, scenario.posts, scenario.pergola, terrain,
                                 streams["posts"])
        if scenario.pergola.enabled:
            extent = (row.rows_per_side - 0.5) * row.spacing + 0.6
            add_pergola(builders["pergola"], names, centre, extent, row.length,
                        scenario.pergola, terrain, streams["pergola"])
        circles, boxes = [*vines.circles, *post_circles], list(vines.boxes)
        obstacles, targets = [], []
        for settings in scenario.obstacles:
            placed, (kind, shape) = add_obstacle(builders["objects"], names, centre, settings,
                                                 terrain, streams["objects"])
            obstacles.append(placed)
            (circles if kind == "circle" else boxes).append(shape)
        for settings in scenario.targets:
            placed, (_, shape) = add_target(builders["objects"], names, centre, settings,
                                            row.spacing, scenario.plants, terrain,
                                            streams["objects"])
            targets.append(placed)
            boxes.append(shape)
        people = add_people(names, scenario.people, centre, terrain, streams["people"])
        return cls(scenario, terrain, centre, rows, vines.plants, tuple(obstacles),
                   tuple(targets), CollisionShapes.build(circles, boxes), builders, tuple(names),
                   people)

    # --- ray casting -------------------------------------------------------------------------

    def cast(self, rays: np.ndarray) -> RayHits:
        return self.caster.cast(rays)

    def tags(self, hits: RayHits, rays: np.ndarray) -> HitTags:
        return self.caster.tags(hits, rays)

    # --- ground truth ------------------------------------------------------------------------

    @property
    def lane_mode(self) -> LaneMode:
        return self.scenario.lane

    @property
    def spacing(self) -> float:
        return self.scenario.row.spacing

    @property
    def row_length(self) -> float:
        return self.scenario.row.length

    def lane_centre_line(self, mode: LaneMode | str | None = None) -> Polyline:
        """Centre of the full row or of its left / right half lane."""
        mode = self._mode(mode)
        if mode is LaneMode.CENTRE:
            return self.centre_line
        sign = 1.0 if mode is LaneMode.LEFT else -1.0
        return self.centre_line.offset(sign * 0.25 * self.spacing)

    def lateral_offset(self, x, y, mode: LaneMode | str | None = None):
        """Signed perpendicular distance to the (lane) centre line, positive to the left."""
        lateral = self.centre_line.project(x, y)[1]
        return lateral - self._lane_shift(mode)

    def paper_lateral_offset(self, x, y, mode: LaneMode | str | None = None):
        """The paper's metric: y minus the midpoint of the two bounding plant rows interpolated
        at the robot's world x (shifted by a quarter spacing in a half-lane mode).

        It equals the perpendicular offset on straight rows along +x and differs on curves.
        """
        middle = 0.5 * (self.row_lines[1].y_at_x(x) + self.row_lines[-1].y_at_x(x))
        return np.asarray(y) - middle - self._lane_shift(mode)

    def progress(self, x, y):
        """Arc length along the centre line from the first plant (negative before the row)."""
        return self.centre_line.project(x, y)[0]

    def row_heading(self, x, y):
        """Direction of the row (world yaw) at the point nearest to (x, y)."""
        return self.centre_line.heading_at(self.progress(x, y))

    def heading_error(self, x, y, yaw):
        """Rover yaw minus row heading, wrapped to (-pi, pi]."""
        error = np.asarray(yaw) - np.asarray(self.row_heading(x, y))
        return np.angle(np.exp(1j * error))

    def start_pose(self) -> Pose2D:
        """Start on the row: start.offset is measured from the row centre line, as in the
        paper's runs that start mid-row and converge to a half lane."""
        start = self.scenario.start
        point = self._row_point(start.along, start.offset)
        heading = float(self.centre_line.heading_at(start.along))
        return Pose2D(float(point[0]), float(point[1]),
                      heading + math.radians(start.heading_deg))

    def goal(self, mode: LaneMode | str | None = None) -> np.ndarray:
        """Row end: on the (lane) centre line, goal.beyond_end past the last plant."""
        along = self.row_length + self.scenario.goal.beyond_end
        return self._row_point(along, self._lane_shift(mode))

    def _row_point(self, along: float, lateral: float) -> np.ndarray:
        return self.centre_line.point_at(along) + lateral * self.centre_line.normal_at(along)

    def ground_height(self, x, y):
        return self.terrain.height(x, y)

    def object_pose(self, object_id: str) -> PlacedObject:
        for item in (*self.obstacles, *self.targets):
            if item.object_id == object_id:
                return item
        raise KeyError(object_id)

    def _mode(self, mode: LaneMode | str | None) -> LaneMode:
        return self.lane_mode if mode is None else LaneMode(mode)

    def _lane_shift(self, mode: LaneMode | str | None) -> float:
        mode = self._mode(mode)
        if mode is LaneMode.CENTRE:
            return 0.0
        return (0.25 if mode is LaneMode.LEFT else -0.25) * self.spacing


def _ground_bounds(
    centre: Polyline, rows: dict[int, Polyline], length: float, start_along: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Axis-aligned ground extent covering every row plus headlands and the start pose."""
    along = np.linspace(min(-HEADLAND, start_along - 3.0), length + HEADLAND, 64)
    points = [centre.point_at(along)]
    for row in rows.values():
        points.append(row.point_at(along))
    stacked = np.concatenate(points)
    low = stacked.min(axis=0) - SIDE_MARGIN
    high = stacked.max(axis=0) + SIDE_MARGIN
    return (float(low[0]), float(high[0])), (float(low[1]), float(high[1]))
