"""Row centre lines as densely sampled polylines with arc length.

A polyline (rather than closed forms per shape) gives one projection routine for straight,
arc and S-shaped rows and for their offset curves (plant rows, half-lane centres), so ground
truth is computed the same way for every scenario.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SAMPLE_STEP = 0.05
EXTENSION = 15.0


@dataclass(frozen=True, eq=False)
class Polyline:
    """Points (M, 2) with arc length s (M,) measured from the row start (s may be negative)."""

    points: np.ndarray
    arc_length: np.ndarray

    def __post_init__(self) -> None:
        if len(self.points) < 2 or self.points.shape[1] != 2:
            raise ValueError("a polyline needs at least two 2D points")

    @classmethod
    def from_points(cls, points: np.ndarray, start_index: int = 0) -> Polyline:
        """Arc length is cumulative chord length, zero at points[start_index]."""
        points = np.asarray(points, dtype=np.float64)
        steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
        arc = np.concatenate(([0.0], np.cumsum(steps)))
        return cls(points, arc - arc[start_index])

    @property
    def start(self) -> float:
        return float(self.arc_length[0])

    @property
    def end(self) -> float:
        return float(self.arc_length[-1])

    def point_at(self, s: float | np.ndarray) -> np.ndarray:
        """Position at arc length s (clamped to the sampled span)."""
        s = np.asarray(s, dtype=np.float64)
        x = np.interp(s, self.arc_length, self.points[:, 0])
        y = np.interp(s, self.arc_length, self.points[:, 1])
        return np.stack([x, y], axis=-1)

    def heading_at(self, s: float | np.ndarray) -> np.ndarray | float:
        """Tangent direction (radians, world frame) of the segment containing s."""
        index = self._segment_index(np.asarray(s, dtype=np.float64))
        delta = self.points[index + 1] - self.points[index]
        heading = np.arctan2(delta[..., 1], delta[..., 0])
        return float(heading) if np.ndim(heading) == 0 else heading

    def normal_at(self, s: float | np.ndarray) -> np.ndarray:
        """Unit left normal (+90 degrees from the tangent)."""
        heading = np.asarray(self.heading_at(s))
        return np.stack([-np.sin(heading), np.cos(heading)], axis=-1)

    def offset(self, lateral: float) -> Polyline:
        """The parallel curve at a signed perpendicular distance (positive to the left).

        Arc length is re-measured along the new curve and keeps zero at the foot of the
        original zero point, so each plant row has its own along-row metric.
        """
        normals = self._vertex_normals()
        points = self.points + lateral * normals
        zero = int(np.argmin(np.abs(self.arc_length)))
        return Polyline.from_points(points, start_index=zero)

    def project(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, ...]:
        """Closest-point projection of query points: (arc length s, signed lateral d).

        Brute force over segments in chunks: rows have a few thousand samples at most and the
        queries are rover poses or a few thousand test points.
        """
        query = np.stack(np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float)), -1)
        shape = query.shape[:-1]
        query = query.reshape(-1, 2)
        starts = self.points[:-1]
        deltas = np.diff(self.points, axis=0)
        lengths_squared = np.maximum(np.einsum("ij,ij->i", deltas, deltas), 1e-18)
        best_s = np.empty(len(query))
        best_d = np.empty(len(query))
        chunk = max(1, 200_000 // len(starts))
        for begin in range(0, len(query), chunk):
            block = query[begin : begin + chunk, None, :] - starts[None]
            fraction = np.clip(np.einsum("qij,ij->qi", block, deltas) / lengths_squared, 0, 1)
            foot = fraction[..., None] * deltas[None]
            distance_squared = np.sum((block - foot) ** 2, axis=-1)
            index = np.argmin(distance_squared, axis=1)
            rows = np.arange(len(index))
            t = fraction[rows, index]
            relative = block[rows, index]
            along_segment = deltas[index]
            cross = along_segment[:, 0] * relative[:, 1] - along_segment[:, 1] * relative[:, 0]
            segment_length = np.sqrt(lengths_squared[index])
            best_s[begin : begin + chunk] = self.arc_length[index] + t * segment_length
            best_d[begin : begin + chunk] = cross / segment_length
        return best_s.reshape(shape), best_d.reshape(shape)

    def y_at_x(self, x: np.ndarray | float) -> np.ndarray | float:
        """y of the curve at a world x; valid while the curve is monotonic in x (rows here
        never turn by more than 100 degrees, and the evaluator's rows are near the x axis)."""
        xs = self.points[:, 0]
        if xs[-1] < xs[0]:
            return np.interp(x, xs[::-1], self.points[::-1, 1])
        return np.interp(x, xs, self.points[:, 1])

    def _segment_index(self, s: np.ndarray) -> np.ndarray:
        index = np.searchsorted(self.arc_length, s, side="right") - 1
        return np.clip(index, 0, len(self.points) - 2)

    def _vertex_normals(self) -> np.ndarray:
        tangents = np.gradient(self.points, axis=0)
        tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
        return np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)


def centre_line(
    shape: str,
    length: float,
    arc_radius: float = 40.0,
    s_curve_amplitude: float = 1.5,
    extension: float = EXTENSION,
    step: float = SAMPLE_STEP,
) -> Polyline:
    """Centre line from (0, 0) heading +x, with straight tangent extensions at both ends.

    The extensions model the headlands, so projections of poses before the row start or past
    its end stay meaningful. Row arc length runs 0..length inside the row.
    """
    count = max(2, math.ceil(length / step) + 1)
    if shape == "straight":
        t = np.linspace(0.0, length, count)
        core = np.stack([t, np.zeros_like(t)], axis=1)
    elif shape == "arc":
        s = np.linspace(0.0, length, count)
        core = np.stack(
            [arc_radius * np.sin(s / arc_radius), arc_radius * (1.0 - np.cos(s / arc_radius))],
            axis=1,
        )
    elif shape == "s_curve":
        core = _s_curve(length, s_curve_amplitude, count)
    else:
        raise ValueError(f"unknown row shape {shape!r}")
    before = _tangent_extension(core[0], core[0] - core[1], extension, step)
    after = _tangent_extension(core[-1], core[-1] - core[-2], extension, step)
    points = np.concatenate([before[::-1], core, after])
    return Polyline.from_points(points, start_index=len(before))


def _s_curve(length: float, amplitude: float, count: int) -> np.ndarray:
    """y = A (u - sin(2 pi u) / (2 pi)), u = x / X: a lateral shift A with zero slope and
    zero curvature at both ends (so it joins straight headlands smoothly); X is solved so the
    arc length equals `length`."""
    extent = length
    for _ in range(6):
        x = np.linspace(0.0, extent, count * 4)
        u = x / extent
        y = amplitude * (u - np.sin(2.0 * math.pi * u) / (2.0 * math.pi))
        arc = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
        extent *= length / arc
    x = np.linspace(0.0, extent, count)
    u = x / extent
    y = amplitude * (u - np.sin(2.0 * math.pi * u) / (2.0 * math.pi))
    return np.stack([x, y], axis=1)


def _tangent_extension(
    origin: np.ndarray, direction: np.ndarray, extension: float, step: float
) -> np.ndarray:
    direction = direction / np.linalg.norm(direction)
    distances = np.arange(1, math.ceil(extension / step) + 1) * step
    return origin + distances[:, None] * direction
