"""Ground height field: slope, cross slope and smooth random bumps.

One analytic height function serves both the rendered mesh and the rover's contact model, so
the pose the rover takes on a bump is the pose the camera is rendered from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vineyard_nav.core.transforms import rotation_from_rpy, rpy_from_rotation
from vineyard_nav.sim.scenario import TerrainSettings

WAVE_COUNT = 12


@dataclass(frozen=True, eq=False)
class Terrain:
    """z(x, y) = tan(slope) x + tan(cross_slope) y + sum of random cosine waves.

    Slope rises along world +x (the row direction at its start), cross slope rises toward +y,
    so a rover driving down the row on a positive cross slope has a positive roll.
    """

    slope: float
    cross_slope: float
    wave_vectors: np.ndarray
    wave_amplitudes: np.ndarray
    wave_phases: np.ndarray

    @classmethod
    def from_settings(cls, settings: TerrainSettings, rng: np.random.Generator) -> Terrain:
        angles = rng.uniform(0.0, 2.0 * math.pi, WAVE_COUNT)
        wavelengths = settings.bump_wavelength * rng.uniform(0.6, 1.6, WAVE_COUNT)
        numbers = 2.0 * math.pi / wavelengths
        vectors = np.stack([numbers * np.cos(angles), numbers * np.sin(angles)], axis=1)
        weights = rng.uniform(0.5, 1.0, WAVE_COUNT)
        # A sum of cosines with random phases has variance sum(a^2) / 2; scale so the
        # standard deviation of the bumps equals bump_height / 2 (peaks near bump_height).
        amplitudes = weights * (0.5 * settings.bump_height) / math.sqrt(
            0.5 * float(np.sum(weights**2))
        )
        phases = rng.uniform(0.0, 2.0 * math.pi, WAVE_COUNT)
        return cls(
            math.radians(settings.slope_deg),
            math.radians(settings.cross_slope_deg),
            vectors,
            amplitudes,
            phases,
        )

    @classmethod
    def flat(cls) -> Terrain:
        return cls(0.0, 0.0, np.zeros((0, 2)), np.zeros(0), np.zeros(0))

    def height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        z = math.tan(self.slope) * x + math.tan(self.cross_slope) * y
        if len(self.wave_amplitudes):
            argument = (
                x[..., None] * self.wave_vectors[:, 0]
                + y[..., None] * self.wave_vectors[:, 1]
                + self.wave_phases
            )
            z = z + np.sum(self.wave_amplitudes * np.cos(argument), axis=-1)
        return z

    def grid(
        self, x_range: tuple[float, float], y_range: tuple[float, float], resolution: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (N, 3) and triangles (M, 3) of a regular height-field mesh."""
        xs = np.linspace(*x_range, max(2, math.ceil((x_range[1] - x_range[0]) / resolution)))
        ys = np.linspace(*y_range, max(2, math.ceil((y_range[1] - y_range[0]) / resolution)))
        grid_x, grid_y = np.meshgrid(xs, ys, indexing="ij")
        vertices = np.stack([grid_x, grid_y, self.height(grid_x, grid_y)], axis=-1).reshape(-1, 3)
        columns = len(ys)
        i, j = np.meshgrid(np.arange(len(xs) - 1), np.arange(columns - 1), indexing="ij")
        corner = (i * columns + j).ravel()
        first = np.stack([corner, corner + columns, corner + columns + 1], axis=1)
        second = np.stack([corner, corner + columns + 1, corner + 1], axis=1)
        return vertices, np.concatenate([first, second])

    def base_pose(
        self, x: float, y: float, yaw: float, length: float, width: float
    ) -> tuple[float, float, float]:
        """(z, roll, pitch) of a rigid base resting on the ground under its footprint.

        A least-squares plane through nine contact samples (corners, edge midpoints, centre)
        stands in for the wheels; the body x axis is the heading projected onto that plane.
        """
        along = np.array([-0.5, 0.0, 0.5]) * length
        across = np.array([-0.5, 0.0, 0.5]) * width
        a, c = np.meshgrid(along, across, indexing="ij")
        a, c = a.ravel(), c.ravel()
        cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
        sample_x = x + a * cos_yaw - c * sin_yaw
        sample_y = y + a * sin_yaw + c * cos_yaw
        heights = self.height(sample_x, sample_y)
        design = np.stack([np.ones_like(a), a, c], axis=1)
        (z, slope_forward, slope_left), *_ = np.linalg.lstsq(design, heights, rcond=None)
        normal_body = np.array([-slope_forward, -slope_left, 1.0])
        yaw_rotation = rotation_from_rpy(0.0, 0.0, yaw)
        normal = yaw_rotation @ (normal_body / np.linalg.norm(normal_body))
        forward = yaw_rotation @ np.array([1.0, 0.0, slope_forward])
        forward /= np.linalg.norm(forward)
        left = np.cross(normal, forward)
        roll, pitch, _ = rpy_from_rotation(np.stack([forward, left, normal], axis=1))
        return float(z), roll, pitch
