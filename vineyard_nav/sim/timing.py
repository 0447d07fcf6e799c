"""Camera frame cost, measured the way the simulator node pays it (rover moving, fresh rng).

Run `python -m vineyard_nav.sim.timing`; numbers on shared 2-core machines vary by 30-50 %
between runs, so compare resolutions or scenes only within one run. CPU time is reported next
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--scenario", default=None, help="scenario YAML path (default: straight)")
    options = parser.parse_args()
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
