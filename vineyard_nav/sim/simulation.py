"""One scenario wired up: world, rover and sensors, for the ROS node and offline runs.

The node only has to forward commands and publish what this returns; everything that decides
what the rover and the camera do lives here, where it can be tested without ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vineyard_nav.core.transforms import CameraMount
from vineyard_nav.sim.camera import CameraFrame, DepthCamera, DepthCameraModel
from vineyard_nav.sim.faults import NO_FAULTS, SensorFaults
from vineyard_nav.sim.lidar import Lidar, LidarModel, LidarScan, lidar_mount
from vineyard_nav.sim.odometry import OdometrySample, WheelOdometry
from vineyard_nav.sim.rover import Rover, RoverState, rover_spec
from vineyard_nav.sim.scenario import MountSettings, Scenario
from vineyard_nav.sim.world import VineyardWorld

# Spawn key of the odometry's random stream: its own, so odometry noise never moves a frame.
ODOMETRY_STREAM = 0x0D0


def mount_from_settings(settings: MountSettings | None, preset: CameraMount) -> CameraMount:
    """The rover preset's mount with the scenario's camera.mount fields (degrees) applied."""
    if settings is None:
        return preset

    def angle(value: float | None, default: float) -> float:
        return default if value is None else math.radians(value)

    return CameraMount(
        preset.x if settings.x is None else settings.x,
        preset.y if settings.y is None else settings.y,
        preset.z if settings.z is None else settings.z,
        angle(settings.roll_deg, preset.roll),
        angle(settings.pitch_deg, preset.pitch),
        angle(settings.yaw_deg, preset.yaw),
    )


@dataclass
class Simulation:
    """World plus rover plus camera (plus a lidar when asked for or when the scenario makes it
    the navigation sensor), all from one scenario."""

    world: VineyardWorld
    rover: Rover
    camera: DepthCamera
    lidar: Lidar | None
    rng: np.random.Generator
    odometry: WheelOdometry | None = field(default=None)

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, with_lidar: bool = False, sensor_seed: int | None = None
    ) -> Simulation:
        world = VineyardWorld.build(scenario)
        spec = rover_spec(scenario.rover)
        rover = Rover.in_world(world, spec)
        mount = mount_from_settings(scenario.camera.mount, spec.camera_mount)
        camera = DepthCamera(world, DepthCameraModel.from_settings(scenario.camera), mount)
        lidar = None
        if with_lidar or scenario.sensor == "lidar":
            lidar = Lidar(world, LidarModel.from_settings(scenario.lidar),
                          lidar_mount(scenario.lidar.mount))
        seed = scenario.seed + 1 if sensor_seed is None else sensor_seed
        odometry = None
        if scenario.odometry.enabled:
            odometry = WheelOdometry(
                scenario.odometry, np.random.default_rng((scenario.seed, ODOMETRY_STREAM)))
        return cls(world, rover, camera, lidar, np.random.default_rng(seed), odometry)

    def step(
        self, command_v: float | None, command_omega: float | None, dt: float, now: float,
        command_time: float | None = None,
    ) -> RoverState:
        """Advance people, rover and odometry from now - dt to now; people move first, so
        the rover's collision check and the recorded clearances see them where they are."""
        people = self.world.people
        if people:
            progress = None
            if people.waiting_for_progress:
                state = self.rover.state
                progress = float(self.world.progress(state.x, state.y))
            people.update(now, progress)
        state = self.rover.step(command_v, command_omega, dt, now, command_time)
        if people:
            spec = self.rover.spec
            people.record_clearance(state.x, state.y, state.yaw, 0.5 * spec.length,
                                    0.5 * spec.width)
            # The rover stops short of the pose that touched them: contact is zero clearance.
            people.record_contact(shape.object_id for shape in state.hits
                                  if shape.kind == "person")
        if self.odometry is not None:
            self.odometry.update(*self.rover.mean_velocity, dt, now)
        return state

    def person_clearances(self) -> dict[str, float]:
        """Ground truth: the smallest gap [m] so far between the rover's footprint and each
        person (0 for contact)."""
        return dict(self.world.people.min_clearance)

    def odometry_sample(self) -> OdometrySample | None:
        """The odometry after the last step (time, pose in odom, twist in base_link), or
        None when the scenario disables it."""
        return None if self.odometry is None else self.odometry.sample

    def capture(self, with_images: bool = False, faults: SensorFaults = NO_FAULTS) -> CameraFrame:
        return self.camera.capture(self.rover.base_to_world(), self.rng, with_images, faults)

    def scan(self, faults: SensorFaults = NO_FAULTS) -> LidarScan:
        if self.lidar is None:
            raise RuntimeError("built without a lidar (with_lidar=False, sensor camera)")
        return self.lidar.scan(self.rover.base_to_world(), self.rng, faults)
