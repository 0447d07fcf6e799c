"""A Velodyne VLP-16-like spinning lidar, for comparison runs against the camera.

The output mirrors the velodyne driver's organised cloud (16 rings x N columns, NaN where a
beam returned nothing) so code written for the real driver's layout can be fed directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.transforms import CameraMount
from vineyard_nav.sim.faults import NO_FAULTS, OCCLUDER_INTENSITY, SensorFaults, lidar_occlusion
from vineyard_nav.sim.linalg import rows_times
from vineyard_nav.sim.meshes import REFLECTIVITY
from vineyard_nav.sim.scenario_sections import LidarMountSettings, LidarSettings
from vineyard_nav.sim.scene import RayCaster

# The scenario's lidar section holds the one set of defaults (and their checks).
_DEFAULT = LidarSettings()


@dataclass(frozen=True)
class LidarModel:
    """VLP-16: 16 beams from -15 to +15 degrees, 0.2 degrees per column at 10 Hz."""

    rings: int = _DEFAULT.rings
    min_elevation_deg: float = _DEFAULT.min_elevation_deg
    max_elevation_deg: float = _DEFAULT.max_elevation_deg
    azimuth_step_deg: float = _DEFAULT.azimuth_step_deg
    min_range: float = _DEFAULT.min_range
    max_range: float = _DEFAULT.max_range
    range_noise: float = _DEFAULT.range_noise
    rotation_rate_hz: float = _DEFAULT.rate
    dropout_fraction: float = _DEFAULT.dropout_fraction

    @classmethod
    def from_settings(cls, settings: LidarSettings) -> LidarModel:
        return cls(settings.rings, settings.min_elevation_deg, settings.max_elevation_deg,
                   settings.azimuth_step_deg, settings.min_range, settings.max_range,
                   settings.range_noise, settings.rate, settings.dropout_fraction)

    @property
    def columns(self) -> int:
        return round(360.0 / self.azimuth_step_deg)

    def directions(self) -> np.ndarray:
        """(rings, columns, 3) unit beams in the lidar frame (x forward, y left, z up).

        Column 0 points forward and the head spins clockwise seen from above, as a Velodyne
        does; ring 0 is the lowest beam, as in the driver's `ring` field.
        """
        elevation = np.radians(np.linspace(self.min_elevation_deg, self.max_elevation_deg,
                                           self.rings))
        azimuth = -np.radians(np.arange(self.columns) * self.azimuth_step_deg)
        elevation, azimuth = np.meshgrid(elevation, azimuth, indexing="ij")
        return np.stack(
            [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
             np.sin(elevation)], axis=-1,
        ).astype(np.float32)


def lidar_mount(settings: LidarMountSettings) -> CameraMount:
    """The scenario's lidar mount as a body-frame mount (radians)."""
    return CameraMount(settings.x, settings.y, settings.z, math.radians(settings.roll_deg),
                       math.radians(settings.pitch_deg), math.radians(settings.yaw_deg))


@dataclass(frozen=True, eq=False)
class LidarScan:
    """Organised arrays of shape (rings, columns); x, y, z in the lidar frame, NaN (and NaN
    intensity) where a beam had no return."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray
    time: np.ndarray
    lidar_to_base: np.ndarray

    def valid_points(self) -> np.ndarray:
        """(N, 3) float32 of the returns, for consumers that want an unorganised cloud."""
        points = np.stack([self.x, self.y, self.z], axis=-1).reshape(-1, 3)
        return points[np.isfinite(points[:, 0])]


class Lidar:
    """Scans a world from a lidar mounted on a base (the mount uses the body frame)."""

    def __init__(
        self,
        world: RayCaster,
        model: LidarModel | None = None,
        mount: CameraMount | None = None,
    ) -> None:
        self.world = world
        self.model = model or LidarModel()
        self.mount = mount or CameraMount(x=0.0, z=0.55)
        self.lidar_to_base = self.mount.matrix(optical=False)
        self._directions = self.model.directions()
        shape = self._directions.shape[:2]
        self._ring = np.broadcast_to(
            np.arange(shape[0], dtype=np.uint16)[:, None], shape
        ).copy()
        period = 1.0 / self.model.rotation_rate_hz
        self._time = np.broadcast_to(
            (np.arange(shape[1]) / shape[1] * period).astype(np.float32), shape
        ).copy()

    def rays(self, base_to_world: np.ndarray) -> np.ndarray:
        """World-frame rays (N, 6) of one revolution from the base pose, ring-major."""
        lidar_to_world = base_to_world @ self.lidar_to_base
        directions = self._directions.reshape(-1, 3)
        rays = np.empty((len(directions), 6), dtype=np.float32)
        rays[:, :3] = lidar_to_world[:3, 3]
        rays[:, 3:] = rows_times(directions, lidar_to_world[:3, :3].T)
        return rays

    def scan(self, base_to_world: np.ndarray, rng: np.random.Generator,
             faults: SensorFaults = NO_FAULTS) -> LidarScan:
        """One full revolution from a fixed pose (motion during the sweep is not modelled).
        Faults act as on the camera: an occluder's range on the beams it covers (the minimum
        range rejects it), or no return at all for invalid_depth."""
        model = self.model
        directions = self._directions.reshape(-1, 3)
        rays = self.rays(base_to_world)
        hits = self.world.cast(rays)
        occlusion = lidar_occlusion(self._directions, faults) if faults.active else None
        depth = hits.depth if occlusion is None else np.minimum(hits.depth, occlusion.range)
        distance = depth + rng.standard_normal(len(directions)).astype(np.float32) * (
            np.float32(model.range_noise)
        )
        returned = hits.hit if occlusion is None else hits.hit | occlusion.covered
        valid = returned & (distance >= model.min_range) & (distance <= model.max_range)
        if model.dropout_fraction > 0.0:
            valid &= rng.random(len(directions)) >= model.dropout_fraction
        if faults.invalid_depth:
            valid[:] = False
        index = np.flatnonzero(valid)
        intensity = np.full(len(directions), np.nan, dtype=np.float32)
        if occlusion is not None:
            on_occluder = occlusion.range[index] < hits.depth[index]
            intensity[index[on_occluder]] = OCCLUDER_INTENSITY
            index_on_world = index[~on_occluder]
        else:
            index_on_world = index
        tags = self.world.tags(hits, index_on_world)
        incidence = np.abs(np.sum(tags.normal * rays[index_on_world, 3:], axis=1))
        intensity[index_on_world] = np.clip(
            REFLECTIVITY[tags.material] * (0.4 + 0.6 * incidence)
            + rng.normal(0.0, 2.0, len(index_on_world)), 0.0, 255.0,
        )
        points = np.full((len(directions), 3), np.nan, dtype=np.float32)
        points[index] = directions[index] * distance[index, None]
        shape = self._directions.shape[:2]
        return LidarScan(
            x=points[:, 0].reshape(shape),
            y=points[:, 1].reshape(shape),
            z=points[:, 2].reshape(shape),
            intensity=intensity.reshape(shape),
            ring=self._ring,
            time=self._time,
            lidar_to_base=self.lidar_to_base,
        )

