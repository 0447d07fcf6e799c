"""A RealSense D455-like depth camera, ray cast into the vineyard world.

Rays are precomputed once per resolution in the optical frame with unit z, so the hit distance
Embree returns is the pixel's depth directly; a frame is then one rotation, one cast and a few
masked array operations. Noise follows the D455's depth RMS error, which grows with the square
of the depth, and is applied along the ray as the stereo matcher's error is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from vineyard_nav.core.transforms import CameraMount
from vineyard_nav.sim.faults import NO_FAULTS, SensorFaults, camera_occlusion
from vineyard_nav.sim.linalg import rows_times
from vineyard_nav.sim.meshes import Material
from vineyard_nav.sim.scenario import CameraSettings
from vineyard_nav.sim.scene import RayCaster

SKY_COLOUR = np.array([175, 200, 230], dtype=np.uint8)
SUN_DIRECTION = np.array([0.3, 0.2, 0.93]) / np.linalg.norm([0.3, 0.2, 0.93])
# The scenario's camera section holds the one set of defaults (and their checks).
_DEFAULT = CameraSettings()


@dataclass(frozen=True)
class DepthCameraModel:
    """Pinhole depth sensor; fx and fy follow from the two FOVs (pixels may be non-square)."""

    width: int = _DEFAULT.width
    height: int = _DEFAULT.height
    horizontal_fov_deg: float = _DEFAULT.horizontal_fov_deg
    vertical_fov_deg: float = _DEFAULT.vertical_fov_deg
    min_range: float = _DEFAULT.min_range
    max_range: float = _DEFAULT.max_range
    noise_coefficient: float = _DEFAULT.noise_coefficient
    dropout_fraction: float = _DEFAULT.dropout_fraction
    colour_noise: float = _DEFAULT.colour_noise

    @classmethod
    def from_settings(cls, settings: CameraSettings) -> DepthCameraModel:
        """The sensor a scenario's camera section describes (each field by its name)."""
        return cls(**{field.name: getattr(settings, field.name) for field in fields(cls)})

    @classmethod
    def d455(cls, width: int = 424, height: int = 240, **overrides: float) -> DepthCameraModel:
        """The D455 depth stream at 424x240 (default) or 848x480."""
        return cls(width=width, height=height, **overrides)

    @property
    def intrinsics(self) -> np.ndarray:
        """K for a sensor_msgs/CameraInfo; integer pixel coordinates are pixel centres (the
        ROS / OpenCV convention), so the principal point of a centred sensor is (W-1)/2."""
        fx = 0.5 * self.width / math.tan(math.radians(0.5 * self.horizontal_fov_deg))
        fy = 0.5 * self.height / math.tan(math.radians(0.5 * self.vertical_fov_deg))
        return np.array([[fx, 0.0, 0.5 * (self.width - 1)], [0.0, fy, 0.5 * (self.height - 1)],
                         [0.0, 0.0, 1.0]])

    def ray_directions(self) -> np.ndarray:
        """(H * W, 3) float32 optical-frame directions with z = 1, row-major over pixels."""
        k = self.intrinsics
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        directions = np.stack(
            [(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones(u.shape)], axis=-1
        )
        return np.ascontiguousarray(directions.reshape(-1, 3), dtype=np.float32)


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """One capture: valid points in the optical frame (z forward, x right, y down).

    points / rgb / material / pixel_index describe only pixels with a valid depth; the images
    (when requested) are full H x W, depth in uint16 millimetres with 0 meaning no data.
    """

    points: np.ndarray
    rgb: np.ndarray
    material: np.ndarray
    pixel_index: np.ndarray
    intrinsics: np.ndarray
    camera_to_base: np.ndarray
    camera_to_world: np.ndarray
    depth_image: np.ndarray | None = None
    colour_image: np.ndarray | None = None


class NoiseTable:
    """Precomputed standard normal samples; a frame takes a random contiguous slice.

    Drawing a million fresh Gaussians costs ~20 ms at 848x480 on 2 cores, more
    than the rest of the post-processing; a random slice of a table 8 frames long is
    statistically the same per frame and costs nothing.
    """

    def __init__(self, length: int, seed: int = 0) -> None:
        self.values = np.random.default_rng(seed).standard_normal(length, dtype=np.float32)

    def draw(self, count: int, rng: np.random.Generator) -> np.ndarray:
        if count > len(self.values):
            return rng.standard_normal(count, dtype=np.float32)
        start = int(rng.integers(0, len(self.values) - count + 1))
        return self.values[start : start + count]


class DepthCamera:
    """Renders frames of a world from a camera mounted on a (moving) base."""

    def __init__(
        self,
        world: RayCaster,
        model: DepthCameraModel | None = None,
        mount: CameraMount | None = None,
        noise_seed: int = 0,
    ) -> None:
        self.world = world
        self.model = model or DepthCameraModel()
        self.mount = mount or CameraMount()
        self.camera_to_base = self.mount.matrix(optical=True)
        self._directions = self.model.ray_directions()
        self._rays = np.empty((len(self._directions), 6), dtype=np.float32)
        self._noise = NoiseTable(8 * 3 * len(self._directions) // 4, seed=noise_seed)

    @property
    def rays(self) -> np.ndarray:
        """World-frame rays (N, 6) of the last capture, e.g. to time the cast alone."""
        return self._rays

    def capture(
        self,
        base_to_world: np.ndarray,
        rng: np.random.Generator,
        with_images: bool = False,
        faults: SensorFaults = NO_FAULTS,
    ) -> CameraFrame:
        """Ray cast one frame from the base pose (4x4 base_link -> world); the rng drives
        noise and dropouts, so a fixed seed gives a fixed frame. Faults put an occluder on
        the rays (whose range the minimum range then rejects) or void every depth."""
        model = self.model
        camera_to_world = base_to_world @ self.camera_to_base
        self._rays[:, :3] = camera_to_world[:3, 3]
        rows_times(self._directions, camera_to_world[:3, :3].T, out=self._rays[:, 3:])
        hits = self.world.cast(self._rays)
        occlusion = camera_occlusion(model.width, model.height, faults) if faults.active else None
        depth = hits.depth if occlusion is None else np.minimum(hits.depth, occlusion.range)
        # Rays have unit optical z, so the hit distance is the depth; the cut at 1.2 x range
        # leaves room for noise to push a far hit back inside the range.
        candidates = np.flatnonzero(depth < np.float32(model.max_range * 1.2))
        true_depth = np.take(depth, candidates)
        noisy = true_depth + self._noise.draw(len(candidates), rng) * (
            np.float32(model.noise_coefficient) * true_depth * true_depth
        )
        keep = (noisy >= model.min_range) & (noisy <= model.max_range)
        if model.dropout_fraction > 0.0:
            keep &= rng.random(len(candidates), dtype=np.float32) >= model.dropout_fraction
        if faults.invalid_depth:
            keep[:] = False
        pixels = candidates[keep]
        millimetres = np.round(noisy[keep] * np.float32(1000.0)).astype(np.uint16)
        points = np.take(self._directions, pixels, axis=0)
        points *= (millimetres * np.float32(1e-3))[:, None]
        # Pixels whose depth is the occluder's carry its colour, not a world tag.
        on_world = slice(None) if occlusion is None else (
            np.take(hits.depth, pixels) <= np.take(occlusion.range, pixels))
        if with_images:
            every = np.flatnonzero(hits.hit)
            tags = self.world.tags(hits, every)
            image = np.empty((model.width * model.height, 3), dtype=np.uint8)
            image[:] = SKY_COLOUR
            image[every] = self._shade(tags.colour, tags.normal, rng)
            if occlusion is not None:
                in_front = occlusion.range < hits.depth
                image[in_front] = occlusion.colour[in_front]
            depth_image = np.zeros(model.width * model.height, dtype=np.uint16)
            depth_image[pixels] = millimetres
            rgb = np.take(image, pixels, axis=0)
            material = np.zeros(len(pixels), dtype=np.uint8)
            world_pixels = pixels[on_world]
            material[on_world] = np.take(tags.material, np.searchsorted(every, world_pixels))
            depth_image = depth_image.reshape(model.height, model.width)
            colour_image = image.reshape(model.height, model.width, 3)
        else:
            tags = self.world.tags(hits, pixels[on_world])
            rgb = np.empty((len(pixels), 3), dtype=np.uint8)
            rgb[on_world] = self._shade(tags.colour, tags.normal, rng)
            material = np.zeros(len(pixels), dtype=np.uint8)
            material[on_world] = tags.material
            if occlusion is not None:
                rgb[~on_world] = occlusion.colour[pixels[~on_world]]
            depth_image = colour_image = None
        return CameraFrame(
            points=points,
            rgb=rgb,
            material=material,
            pixel_index=pixels.astype(np.int32),
            intrinsics=model.intrinsics,
            camera_to_base=self.camera_to_base,
            camera_to_world=camera_to_world,
            depth_image=depth_image,
            colour_image=colour_image,
        )

    def _shade(
        self, colour: np.ndarray, normal: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """Lambert-like shading from a fixed sun plus per-channel sensor noise."""
        light = np.abs(rows_times(normal, SUN_DIRECTION[:, None])[:, 0])
        light *= np.float32(0.4)
        light += np.float32(0.6)
        shaded = colour * light[:, None]
        if self.model.colour_noise > 0.0:
            noise = self._noise.draw(shaded.size, rng).reshape(shaded.shape)
            shaded += noise * np.float32(self.model.colour_noise)
        np.clip(shaded, 0, 255, out=shaded)
        return shaded.astype(np.uint8)


def material_fractions(frame: CameraFrame) -> dict[str, float]:
    """Share of the frame's points per material; handy to sanity-check a scene."""
    if len(frame.material) == 0:
        return {}
    counts = np.bincount(frame.material, minlength=len(Material))
    return {m.name.lower(): float(counts[m]) / len(frame.material) for m in Material if counts[m]}


def organised_cloud(frame: CameraFrame, model: DepthCameraModel) -> tuple[np.ndarray, np.ndarray]:
    """The frame as realsense2_camera's pointcloud.ordered_pc lays it out: one point per
    pixel, row-major (height x width), NaN x y z and black where there is no depth."""
    count = model.width * model.height
    points = np.full((count, 3), np.nan, dtype=np.float32)
    rgb = np.zeros((count, 3), dtype=np.uint8)
    points[frame.pixel_index] = frame.points
    rgb[frame.pixel_index] = frame.rgb
    return points, rgb
