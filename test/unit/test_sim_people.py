"""Moving meshes in the ray caster and the people built on them: paths, triggers, sensing,
collisions and clearance ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vineyard_nav.core.transforms import transform_points
from vineyard_nav.sim.dynamic import DynamicScene, MovingMesh, rays_near_cylinder
from vineyard_nav.sim.meshes import Material, MeshBuilder, box_template, instance, rotation_z
from vineyard_nav.sim.people import person_mesh, rectangle_distance, timed_path
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.scenario_sections import PersonSettings, WaypointSettings
from vineyard_nav.sim.scene import TaggedScene
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.sim.world import VineyardWorld

BOX = box_template()


def box(centre, size, material=Material.OBSTACLE, colour=(200, 40, 30), number=0):
    builder = MeshBuilder()
    vertices, triangles = instance(BOX, np.array([size]), rotation_z(np.zeros(1)),
                                   np.array([centre]))
    builder.add(vertices, triangles, material, colour, number)
    return builder


def pose(x: float, y: float, yaw: float = 0.0, z: float = 0.0) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = rotation_z(np.array([yaw]))[0]
    matrix[:3, 3] = (x, y, z)
    return matrix


def horizontal_fan(origin=(0.0, 0.0, 0.5), count=721) -> np.ndarray:
    angles = np.radians(np.linspace(-90.0, 90.0, count))
    rays = np.zeros((count, 6), np.float32)
    rays[:, :3] = origin
    rays[:, 3], rays[:, 4] = np.cos(angles), np.sin(angles)
    return rays


@pytest.fixture
def scene_with_mover():
    wall = TaggedScene({"wall": box((10.0, 0.0, 1.0), (0.2, 40.0, 4.0), Material.POST)})
    mover = MovingMesh(box((0.0, 0.0, 0.5), (0.4, 0.4, 1.0), Material.PERSON, (10, 200, 10), 7))
    return DynamicScene(wall, [mover]), mover


def test_a_moving_mesh_is_seen_at_its_current_pose_and_hides_what_is_behind(scene_with_mover):
    scene, mover = scene_with_mover
    rays = horizontal_fan()
    mover.set_pose(pose(3.0, 0.0))
    hits = scene.cast(rays)
    ahead = np.argmin(np.abs(np.arctan2(rays[:, 4], rays[:, 3])))
    assert hits.depth[ahead] == pytest.approx(2.8, abs=1e-4)
    aside = np.argmin(np.abs(np.arctan2(rays[:, 4], rays[:, 3]) + math.radians(30.0)))
    tags = scene.tags(hits, np.array([ahead, aside]))
    assert list(tags.material) == [Material.PERSON, Material.POST]
    assert tags.object_index[0] == 7 and tuple(tags.colour[0]) == (10, 200, 10)
    # Moved to the left and turned 90 degrees: straight ahead sees the wall again.
    mover.set_pose(pose(3.0, 2.0, math.pi / 2))
    moved = scene.cast(rays)
    assert moved.depth[ahead] == pytest.approx(9.9, abs=1e-4)
    towards = np.argmin(np.abs(np.arctan2(rays[:, 4], rays[:, 3]) - math.atan2(2.0, 3.0)))
    distance = 2.8 / math.cos(math.atan2(2.0, 3.0))  # enters through the face at x = 2.8
    assert moved.depth[towards] == pytest.approx(distance, abs=0.03)
    assert scene.tags(moved, np.array([towards])).material[0] == Material.PERSON
    # The normal comes back in the world frame (in the mesh's own frame it is +y).
    np.testing.assert_allclose(moved.normal[towards], (-1.0, 0.0, 0.0), atol=1e-6)


def test_a_mesh_behind_a_static_surface_stays_hidden(scene_with_mover):
    scene, mover = scene_with_mover
    mover.set_pose(pose(12.0, 0.0))
    hits = scene.cast(horizontal_fan())
    assert np.all(hits.depth[np.isfinite(hits.depth)] >= 9.89)
    assert set(scene.tags(hits, np.flatnonzero(hits.hit)).material) == {Material.POST}


def test_the_cylinder_cull_keeps_every_ray_that_hits():
    mover = MovingMesh(person_mesh(PersonSettings(), 0, np.random.default_rng(0)))
    mover.set_pose(pose(2.0, 0.3, 0.7, z=0.1))
    rng = np.random.default_rng(1)
    rays = np.zeros((20000, 6), np.float32)
    rays[:, :3] = rng.uniform([-1, -2, 0], [0, 2, 2.5], (20000, 3))
    rays[:, 3:] = rng.normal(size=(20000, 3)) * rng.uniform(0.5, 2.0, (20000, 1))
    rays[:, 3] = np.abs(rays[:, 3])
    local = rays.copy()
    local[:, :3] = (rays[:, :3] - mover.pose[:3, 3]) @ mover.pose[:3, :3]
    local[:, 3:] = rays[:, 3:] @ mover.pose[:3, :3]
    import open3d as o3d

    truth = mover.scene.cast_rays(o3d.core.Tensor(local.astype(np.float32)))["t_hit"].numpy()
    hitting = set(np.flatnonzero(np.isfinite(truth)))
    axis = mover.pose[:2, :2] @ mover.axis + mover.pose[:2, 3]
    z_range = (mover.bottom + 0.1, mover.top + 0.1)
    candidates = rays_near_cylinder(rays, axis, mover.radius, z_range,
                                    np.full(len(rays), np.inf, np.float32))
    assert len(hitting) > 100
    assert hitting <= set(candidates)
    assert len(candidates) < 3 * len(hitting)


def test_the_person_is_legs_torso_and_head_of_the_set_size():
    settings = PersonSettings(size=(0.45, 0.3, 1.7), colour="#3c5a96")
    builder = person_mesh(settings, 3, np.random.default_rng(0))
    vertices, _, colours, materials, objects = builder.arrays()
    extent = vertices.max(axis=0) - vertices.min(axis=0)
    np.testing.assert_allclose(extent, (0.3, 0.45, 1.7), atol=0.01)
    assert vertices[:, 2].min() == pytest.approx(0.0, abs=1e-6)
    assert set(materials) == {Material.PERSON} and set(objects) == {3}
    shirt = np.abs(colours.astype(int) - (60, 90, 150)).sum(axis=1) < 60
    trousers = np.abs(colours.astype(int) - (46, 46, 58)).sum(axis=1) < 30
    assert (np.count_nonzero(shirt), np.count_nonzero(trousers)) == (3 * 12, 2 * 12)


def test_a_timed_path_walks_stands_and_faces_the_way_it_goes():
    settings = PersonSettings(path=(
        WaypointSettings(along=10.0, lateral=1.5, time=0.0),
        WaypointSettings(along=10.0, lateral=0.0, time=1.5, wait=4.0),
        WaypointSettings(along=14.0, lateral=0.0, time=9.5),
    ))
    path = timed_path(settings, VineyardWorld.build(Scenario()).centre_line)
    assert path.position(-1.0)[:2] == pytest.approx((10.0, 1.5))
    x, y, heading = path.position(0.75)
    assert (x, y) == pytest.approx((10.0, 0.75)) and heading == pytest.approx(-math.pi / 2)
    for elapsed in (1.5, 3.0, 5.5):
        x, y, heading = path.position(elapsed)
        assert (x, y) == pytest.approx((10.0, 0.0), abs=1e-9)
        assert heading == pytest.approx(-math.pi / 2)
    x, y, heading = path.position(7.5)
    assert (x, y) == pytest.approx((12.0, 0.0)) and heading == pytest.approx(0.0)
    assert path.position(100.0)[:2] == pytest.approx((14.0, 0.0))


def crossing_scenario(**person) -> Scenario:
    """A person who walks from the left row across the lane, 3 m ahead of the start."""
    settings = {"id": "worker", "path": [
        {"along": 3.5, "lateral": 1.2, "time": 0.0},
        {"along": 3.5, "lateral": -1.2, "time": 4.0}], **person}
    return Scenario.from_dict({"seed": 1, "people": [settings]})


def person_centroid(frame) -> np.ndarray:
    points = transform_points(frame.points, frame.camera_to_world)
    return points[frame.material == Material.PERSON].mean(axis=0)


def test_the_camera_sees_the_person_where_the_clock_has_walked_them():
    simulation = Simulation.from_scenario(crossing_scenario())
    world = simulation.world
    centroids = []
    for now in (1.0, 2.0, 3.0):
        simulation.step(None, None, 0.02, now)
        frame = simulation.capture()
        assert np.count_nonzero(frame.material == Material.PERSON) > 500
        centroids.append(person_centroid(frame))
    lateral = [float(world.lateral_offset(c[0], c[1])) for c in centroids]
    np.testing.assert_allclose(lateral, [0.6, 0.0, -0.6], atol=0.08)
    assert all(3.3 < c[0] < 3.6 for c in centroids)
    hits = simulation.world.cast(simulation.camera.rays)
    person = np.flatnonzero(simulation.world.tags(hits, np.flatnonzero(hits.hit)).material
                            == Material.PERSON)
    assert len(person) > 0
    assert world.object_names[world.people.person("worker").mesh.objects[0]] == "worker"


def test_a_person_waits_for_the_rover_progress_trigger():
    simulation = Simulation.from_scenario(crossing_scenario(trigger_along=2.0))
    worker = simulation.world.people.person("worker")
    now = 0.0
    while simulation.world.progress(simulation.rover.state.x, 0.0) < 2.0:
        now += 0.05
        simulation.step(0.5, 0.0, 0.05, now)
        assert worker.y == pytest.approx(1.2)
    started = now
    for _ in range(40):  # two more seconds
        now += 0.05
        simulation.step(0.0, 0.0, 0.05, now)
    assert worker.triggered_at == pytest.approx(started + 0.05)
    assert worker.y == pytest.approx(1.2 - 2.4 * (now - worker.triggered_at) / 4.0, abs=1e-6)


def test_a_timed_trigger_starts_the_walk_on_the_clock():
    simulation = Simulation.from_scenario(crossing_scenario(trigger_time=5.0))
    worker = simulation.world.people.person("worker")
    simulation.step(None, None, 0.1, 4.9)
    assert worker.y == pytest.approx(1.2)
    simulation.step(None, None, 0.1, 7.0)
    assert worker.y == pytest.approx(0.0)


def test_driving_into_a_standing_person_is_a_collision_with_them():
    scenario = Scenario.from_dict({"seed": 1, "people": [
        {"id": "worker", "path": [{"along": 3.0, "lateral": 0.0}]}]})
    simulation = Simulation.from_scenario(scenario)
    clearances = []
    now = 0.0
    for _ in range(200):
        now += 0.05
        state = simulation.step(0.5, 0.0, 0.05, now)
        clearances.append(simulation.person_clearances()["worker"])
        if state.collision:
            break
    assert state.collision and simulation.rover.collided_with == {"worker"}
    assert simulation.person_clearances()["worker"] == 0.0
    assert np.all(np.diff(clearances) <= 1e-12)
    half_length = 0.5 * simulation.rover.spec.length
    assert state.x == pytest.approx(3.0 - 0.15 - half_length, abs=0.03)


def test_passing_beside_a_person_keeps_the_smallest_gap():
    scenario = Scenario.from_dict({"seed": 1, "people": [
        {"id": "worker", "path": [{"along": 3.0, "lateral": 0.6}], "size": [0.4, 0.3, 1.7]}]})
    simulation = Simulation.from_scenario(scenario)
    now = 0.0
    for _ in range(200):
        now += 0.05
        state = simulation.step(0.5, 0.0, 0.05, now)
    assert not state.collision and state.x > 4.0
    # Standing facing down the row: the shoulders (0.4 m) span the lateral gap.
    gap = simulation.person_clearances()["worker"]
    assert gap == pytest.approx(0.6 - 0.2 - 0.5 * simulation.rover.spec.width, abs=0.01)


def test_rectangle_distance():
    unit = (0.5, 0.5)
    assert rectangle_distance((0, 0, 0, unit), (3, 0, 0, unit)) == pytest.approx(2.0)
    assert rectangle_distance((0, 0, 0, unit), (0.9, 0, 0, unit)) == 0.0
    assert rectangle_distance((0, 0, 0, unit), (3, 3, 0, unit)) == pytest.approx(2 * math.sqrt(2))
    turned = rectangle_distance((0, 0, 0, unit), (2, 0, math.pi / 4, unit))
    assert turned == pytest.approx(2 - 0.5 - math.sqrt(0.5))


def test_moving_people_leave_the_static_world_alone():
    plain = VineyardWorld.build(Scenario(seed=1))
    peopled = VineyardWorld.build(crossing_scenario())
    assert plain.scene.triangle_count == peopled.scene.triangle_count
    assert [p.x for p in plain.plants] == [p.x for p in peopled.plants]


@pytest.mark.parametrize(
    ("person", "message"),
    [
        ({"trigger_along": 3.0, "trigger_time": 1.0}, r"not both"),
        ({"path": []}, r"at least one waypoint"),
        ({"path": [{"time": 2.0, "wait": 2.0}, {"time": 3.0}]}, r"previous time \+ wait"),
        ({"path": [{"along": 0.0}, {"along": 10.0, "time": 1.0}]}, r"faster than"),
        ({"size": [0.45, 0.3, 2.5]}, r"height"),
        ({"colour": "plaid"}, r"unknown colour"),
        ({"path": [{"along": 90.0}]}, r"path\[\].along"),
    ],
)
def test_invalid_people_fail_with_the_field_named(person, message):
    with pytest.raises(ValueError, match=message):
        Scenario.from_dict({"people": [{"id": "p", **person}]})
    with pytest.raises(ValueError, match="ids must be unique"):
        Scenario.from_dict({"people": [{"id": "a"}], "obstacles": [{"id": "a"}]})
