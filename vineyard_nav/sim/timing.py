"""Camera frame cost, measured the way the simulator node pays it (rover moving, fresh rng).

Run `python -m vineyard_nav.sim.timing`; numbers on shared 2-core machines vary by 30-50 %
between runs, so compare resolutions or scenes only within one run. `--people` measures what
a walking person adds to a frame's ray cast instead, as the median of paired casts (one
without, one with), which cancels most of that drift. CPU time is reported next
to wall time because Embree uses both cores: wall time near CPU time / 2 means the machine was
free, wall time near CPU time means another process held a core.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.simulation import Simulation


def measure_camera(
    width: int, height: int, frames: int = 30, scenario: Scenario | None = None,
    with_images: bool = False,
) -> dict[str, float]:
    """Median and 90th percentile wall ms, median CPU ms, median cast ms, median points."""
    scenario = scenario or Scenario()
    camera = dataclasses.replace(scenario.camera, width=width, height=height)
    simulation = Simulation.from_scenario(dataclasses.replace(scenario, camera=camera))
    simulation.capture(with_images)
    wall, cpu, cast, points = [], [], [], []
    for index in range(frames):
        simulation.step(0.5, 0.0, 0.1, 0.1 * (index + 1))
        started, started_cpu = time.perf_counter(), time.process_time()
        frame = simulation.capture(with_images)
        wall.append(time.perf_counter() - started)
        cpu.append(time.process_time() - started_cpu)
        started = time.perf_counter()
        simulation.world.cast(simulation.camera.rays)
        cast.append(time.perf_counter() - started)
        points.append(len(frame.points))
    return {
        "wall_ms_median": 1e3 * float(np.median(wall)),
        "wall_ms_p90": 1e3 * float(np.percentile(wall, 90)),
        "cpu_ms_median": 1e3 * float(np.median(cpu)),
        "cast_ms_median": 1e3 * float(np.median(cast)),
        "points_median": float(np.median(points)),
    }


def measure_person(distance: float, frames: int = 40, width: int = 424, height: int = 240,
                   lidar: bool = False) -> dict[str, float]:
    """A frame's cast with and without a person standing `distance` ahead on the centre line
    (negative: behind the rover), seen by the camera or the VLP-16 on its mast: median ms of
    each and of the paired difference, and how many rays reach the person's bounding
    cylinder."""
    from vineyard_nav.sim.dynamic import rays_near_cylinder

    scenario = Scenario.from_dict({"people": [{"id": "worker", "path": [
        {"along": Scenario().start.along + distance, "lateral": 0.0}]}]})
    camera = dataclasses.replace(scenario.camera, width=width, height=height)
    simulation = Simulation.from_scenario(dataclasses.replace(scenario, camera=camera),
                                          with_lidar=lidar)
    if lidar:
        rays = simulation.lidar.rays(simulation.rover.base_to_world())
    else:
        simulation.capture()
        rays = simulation.camera.rays.copy()
    world = simulation.world
    static, dynamic = [], []
    for _ in range(frames):
        started = time.perf_counter()
        world.scene.cast(rays)
        static.append(time.perf_counter() - started)
        started = time.perf_counter()
        world.cast(rays)
        dynamic.append(time.perf_counter() - started)
    mesh = world.people.meshes[0]
    pose = mesh.pose
    candidates = rays_near_cylinder(rays, pose[:2, :2] @ mesh.axis + pose[:2, 3], mesh.radius,
                                    (mesh.bottom + pose[2, 3], mesh.top + pose[2, 3]),
                                    world.scene.cast(rays).depth)
    return {
        "static_ms_median": 1e3 * float(np.median(static)),
        "with_person_ms_median": 1e3 * float(np.median(dynamic)),
        "added_ms_median": 1e3 * float(np.median(np.subtract(dynamic, static))),
        "candidate_rays": float(len(candidates)),
        "rays": float(len(rays)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--scenario", default=None, help="scenario YAML path (default: straight)")
    parser.add_argument("--people", action="store_true",
                        help="measure the cast cost a walking person adds instead")
    options = parser.parse_args()
    if options.people:
        for lidar in (False, True):
            for distance in (2.0, 4.0, -3.0):
                result = measure_person(distance, options.frames, lidar=lidar)
                print(f"{'lidar ' if lidar else 'camera'} person {distance:4.1f} m ahead: cast "
                      f"{result['static_ms_median']:5.1f} ms, with person "
                      f"{result['with_person_ms_median']:5.1f} ms, added "
                      f"{result['added_ms_median']:5.2f} ms ({result['candidate_rays']:.0f} of "
                      f"{result['rays']:.0f} rays near the person)")
        return
    scenario = Scenario.from_yaml(options.scenario) if options.scenario else Scenario()
    for width, height in ((424, 240), (848, 480)):
        for with_images in (False, True):
            result = measure_camera(width, height, options.frames, scenario, with_images)
            label = "cloud+images" if with_images else "cloud"
            print(f"{scenario.name} {width}x{height} {label:12s} "
                  f"wall {result['wall_ms_median']:6.1f} ms (p90 {result['wall_ms_p90']:6.1f}) "
                  f"cpu {result['cpu_ms_median']:6.1f} ms  cast {result['cast_ms_median']:6.1f} ms"
                  f"  points {result['points_median']:.0f}")


if __name__ == "__main__":
    main()
