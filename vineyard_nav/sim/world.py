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
from vineyard_nav.sim.block import (
    BlockLane,
    BlockLayout,
    block_layout,
    row_lateral,
    side_ground,
)
from vineyard_nav.sim.centerline import Polyline, centre_line
from vineyard_nav.sim.collision import CollisionShapes, Shape
from vineyard_nav.sim.dynamic import DynamicScene
from vineyard_nav.sim.ground import add_grass, add_ground, add_weeds
from vineyard_nav.sim.headland import HeadlandBoundary, add_boundary
from vineyard_nav.sim.meshes import MeshBuilder
from vineyard_nav.sim.objects import PlacedObject, add_obstacle, add_target
from vineyard_nav.sim.people import People, add_people
from vineyard_nav.sim.plants import Plant, PlantGeometry, add_pergola, add_plants, add_posts
from vineyard_nav.sim.scenario import HeadlandSettings, Scenario
from vineyard_nav.sim.scene import HitTags, RayHits, TaggedScene
from vineyard_nav.sim.terrain import Terrain

SIDE_MARGIN = 1.5
# Ground beyond a hedge or fence, so it stands on the ground rather than at its edge.
BOUNDARY_MARGIN = 1.0
STREAMS = ("terrain", "plants", "posts", "pergola", "ground", "grass", "weeds", "objects",
           "people", "block", "headland")
Circle = tuple[float, float, float, Shape]
Box = tuple[float, float, float, float, float, Shape]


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
        layout: BlockLayout | None = None,
        boundaries: tuple[HeadlandBoundary, ...] = (),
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
        self.layout = layout or BlockLayout(
            rows, dict.fromkeys(rows, scenario.row.length),
            {0: BlockLane(0, centre, -1, 1, 0.0, scenario.row.length)})
        self.lanes: dict[int, BlockLane] = self.layout.lanes
        self.boundaries = boundaries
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
        layout = block_layout(scenario, centre, streams["block"])
        rows = layout.rows
        names: list[str] = []
        builders = {name: MeshBuilder() for name in
                    ("ground", "grass", "plants", "posts", "pergola", "objects", "headland")}
        bounds = _ground_bounds(centre, rows, layout.far_end, scenario.start.along,
                                scenario.headland, side_ground(scenario, SIDE_MARGIN))
        add_ground(builders["ground"], names, terrain, bounds, scenario.terrain.resolution,
                   scenario.grass.density > 0, streams["ground"])
        add_grass(builders["grass"], names, terrain, bounds, scenario.grass, streams["grass"])
        add_weeds(builders["grass"], names, terrain, centre, row.length, row.spacing,
                  scenario.grass, streams["weeds"])
        vines = _add_vines(builders["plants"], names, layout, centre, scenario, terrain,
                           streams["plants"])
        post_circles: list[Circle] = []
        for index in sorted(rows):  # row by row, each its own length, one shared stream
            post_circles += add_posts(builders["posts"], names, {index: rows[index]}, centre,
                                      layout.row_ends[index], scenario.plants, scenario.posts,
                                      scenario.pergola, terrain, streams["posts"])
        if scenario.pergola.enabled:
            extent = max(abs(row_lateral(index, row.spacing)) for index in rows) + 0.6
            add_pergola(builders["pergola"], names, centre, extent, layout.far_end,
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
        boundaries = _add_boundaries(builders["headland"], names, layout, centre, scenario,
                                     terrain, streams["headland"], circles, boxes)
        people = add_people(names, scenario.people, centre, terrain, streams["people"])
        return cls(scenario, terrain, centre, rows, vines.plants, tuple(obstacles),
                   tuple(targets), CollisionShapes.build(circles, boxes), builders, tuple(names),
                   people, layout, boundaries)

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

    def lane_centre_line(self, lane: int | LaneMode | str | None = None,
                         mode: LaneMode | str | None = None) -> Polyline:
        """Centre of a lane of the block, or of its left / right half lane (mode, default the
        scenario's). lane is a lane index (0 the start lane, +1 the next lane to the left,
        -1 to the right); lane_centre_line(mode) still means the start lane."""
        if lane is None or isinstance(lane, LaneMode | str):
            if mode is not None and lane is not None:
                raise ValueError("give the mode once: lane_centre_line(lane_index, mode)")
            lane, mode = 0, lane if mode is None else mode
        line = self.lane(lane).centre_line
        shift = self._lane_shift(mode)
        return line if shift == 0.0 else line.offset(shift)

    def lateral_offset(self, x, y, mode: LaneMode | str | None = None, lane: int = 0):
        """Signed perpendicular distance to the (half) lane's centre line, positive to the
        left; lanes are parallel to the start lane, so one projection serves them all."""
        lateral = self.centre_line.project(x, y)[1]
        return lateral - lane * self.spacing - self._lane_shift(mode)

    # --- lanes of the block ------------------------------------------------------------------

    @property
    def lane_indices(self) -> tuple[int, ...]:
        """Every lane of the block, right to left (-lanes_right .. lanes_left)."""
        return tuple(sorted(self.lanes))

    def lane(self, index: int) -> BlockLane:
        try:
            return self.lanes[int(index)]
        except KeyError:
            raise KeyError(f"no lane {index}; the block has lanes {self.lane_indices}") from None

    def lane_at(self, x: float, y: float) -> int | None:
        """The lane whose strip (between its two bounding rows, extended through the
        headlands) holds the point, or None outside the block."""
        lateral = float(self.centre_line.project(x, y)[1])
        index = math.floor(lateral / self.spacing + 0.5)
        return index if index in self.lanes else None

    def lane_rows(self, index: int) -> tuple[int, int]:
        """(right, left) plant row indices bounding a lane (keys of row_lines)."""
        return self.lane(index).rows

    def lane_start(self, index: int) -> np.ndarray:
        """Where a lane's rows begin, on its centre line."""
        return self.lane(index).start_point

    def lane_end(self, index: int) -> np.ndarray:
        """Where the longer of a lane's two rows ends, on its centre line."""
        return self.lane(index).end_point

    def lane_progress(self, x, y, index: int):
        """Arc length along a lane's centre line from its start (negative before it)."""
        return self.lane(index).centre_line.project(x, y)[0]

    def row_end(self, row: int) -> float:
        """Start-lane arc length level with a plant row's far end (row.length + offset)."""
        return self.layout.row_ends[row]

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
        """Row end: on the (lane) centre line, goal.beyond_end past the last plant of the
        longer of the two rows bounding the start lane."""
        along = self.lanes[0].end + self.scenario.goal.beyond_end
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


def _add_vines(builder: MeshBuilder, names: list[str], layout: BlockLayout, centre: Polyline,
               scenario: Scenario, terrain: Terrain, rng: np.random.Generator) -> PlantGeometry:
    """Vines row by row, each row to its own end; rows in index order from one stream draw
    exactly what a single call over all rows would."""
    plants: list[Plant] = []
    circles: list[Circle] = []
    boxes: list[Box] = []
    for index in sorted(layout.rows):
        row = add_plants(builder, names, {index: layout.rows[index]}, centre,
                         layout.row_ends[index], scenario.plants, scenario.pergola, terrain, rng)
        plants += row.plants
        circles += row.circles
        boxes += row.boxes
    return PlantGeometry(tuple(plants), circles, boxes)


def _add_boundaries(builder: MeshBuilder, names: list[str], layout: BlockLayout,
                    centre: Polyline, scenario: Scenario, terrain: Terrain,
                    rng: np.random.Generator, circles: list[Circle], boxes: list[Box]
                    ) -> tuple[HeadlandBoundary, ...]:
    """The hedge or fence past the far row ends (and before the row starts if asked for),
    across the block and its side margins; their collision shapes join circles and boxes."""
    headland = scenario.headland
    if headland.boundary == "none":
        return ()
    spacing = scenario.row.spacing
    lateral = (row_lateral(min(layout.rows), spacing) - SIDE_MARGIN,
               row_lateral(max(layout.rows), spacing) + SIDE_MARGIN)
    ends = [("far", layout.far_end + headland.depth)]
    if headland.start_boundary:
        ends.append(("start", -headland.depth))
    boundaries = []
    for end, along in ends:
        boundary, new_circles, new_boxes = add_boundary(
            builder, names, headland.boundary, f"{headland.boundary}_{end}", along, centre,
            lateral, headland.hedge_height, terrain, rng)
        boundaries.append(boundary)
        circles += new_circles
        boxes += new_boxes
    return tuple(boundaries)


def _ground_bounds(
    centre: Polyline, rows: dict[int, Polyline], far_end: float, start_along: float,
    headland: HeadlandSettings, side_margin: float = SIDE_MARGIN,
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Axis-aligned ground extent covering every row plus headlands, the start pose and
    side_margin beside the outer rows."""
    near = min(-headland.depth, start_along - 3.0)
    far = far_end + headland.depth
    if headland.boundary != "none":
        far += BOUNDARY_MARGIN
        if headland.start_boundary:
            near = min(near, -headland.depth - BOUNDARY_MARGIN)
    along = np.linspace(near, far, 64)
    points = [centre.point_at(along)]
    for row in rows.values():
        points.append(row.point_at(along))
    stacked = np.concatenate(points)
    low = stacked.min(axis=0) - side_margin
    high = stacked.max(axis=0) + side_margin
    return (float(low[0]), float(high[0])), (float(low[1]), float(high[1]))
