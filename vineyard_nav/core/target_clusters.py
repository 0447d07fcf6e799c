"""Clusters of target-coloured points and their measurements, for the target detector.

Connected voxel components, robust extents and the nearest layer of a face: the geometry
that turns the few points the colour test keeps into box-sized objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Offsets of half of the 26-neighbourhood: each voxel pair is then linked exactly once.
_HALF_NEIGHBOURHOOD = np.array(
    [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
     if (dx, dy, dz) > (0, 0, 0)], dtype=np.int64)
# Robust extents (over voxel centroids) ignore the odd flying pixel at depth discontinuities.
_EXTENT_PERCENTILES = (0.5, 99.5)


@dataclass(slots=True)
class Group:
    """Fragments merged into one object so far, with their joint bounds."""

    low: np.ndarray
    high: np.ndarray
    parts: list[np.ndarray]
    first: ClusterShape


@dataclass(frozen=True, slots=True)
class ClusterShape:
    """What the gates and scores need from one cluster, measured once."""

    low: np.ndarray
    high: np.ndarray
    long_side: float
    short_side: float
    point_count: int
    points: np.ndarray

    @property
    def height(self) -> float:
        return float(self.high[2] - self.low[2])


def measure(cluster: np.ndarray, voxel_size: float) -> ClusterShape:
    """Robust bounds and footprint of a cluster, from its voxel centroids.

    An edge voxel is on average half occupied, so its centroid sits about a quarter voxel
    inside the surface: that quarter voxel is given back on each side.
    """
    centroids = _voxel_centroids(cluster, voxel_size)
    low, high = np.percentile(centroids, _EXTENT_PERCENTILES, axis=0)
    margin = 0.25 * voxel_size
    long_side, short_side = _footprint_extents(centroids)
    return ClusterShape(low - margin, high + margin, long_side + 2.0 * margin,
                         short_side + 2.0 * margin, len(cluster), cluster)


def indices_within(points: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Indices of the points inside an axis-aligned box.

    Column by column, each test only on the survivors of the previous one: the first
    (x) band already leaves a tenth of the cloud, so this is several times faster than a
    broadcast comparison of the whole (N, 3) array.
    """
    low, high = low.astype(points.dtype), high.astype(points.dtype)
    column = points[:, 0]
    indices = np.flatnonzero((column >= low[0]) & (column <= high[0]))
    for axis in range(1, points.shape[1]):
        column = points[indices, axis]
        indices = indices[(column >= low[axis]) & (column <= high[axis])]
    return indices


def points_near(xyz: np.ndarray, shapes: list[ClusterShape]) -> np.ndarray:
    """Indices of cloud points in the horizontal box around all shapes: one pass over the
    whole cloud, whatever the number of candidate objects."""
    low = np.min([shape.low[:2] for shape in shapes], axis=0)
    high = np.max([shape.high[:2] for shape in shapes], axis=0)
    return indices_within(xyz[:, :2], low, high)


def near_layer_median(coordinates: np.ndarray, near_bound: float, voxel_size: float) -> float:
    """Where the surface nearest the camera is along one axis: the median of the points in
    the layer beyond the robust near bound (which noise pushes toward the camera)."""
    layer = coordinates[coordinates <= near_bound + 2.0 * voxel_size]
    return float(np.median(layer)) if len(layer) else near_bound


def size_ratio(measured: float, expected: float) -> float:
    """Symmetric size match in [0, 1]: 1 when equal, 0.5 at half or double."""
    if measured <= 0.0 or expected <= 0.0:
        return 0.0
    return min(measured, expected) / max(measured, expected)


def _voxel_centroids(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """One mean point per occupied voxel.

    A camera puts many more points on a crate's near face than on its top, which it sees at a
    grazing angle from afar; equalising the density keeps the sparse far edge in the extents,
    and averaging inside a voxel shrinks the depth noise that inflates the near edge.
    """
    keys, _ = _voxel_keys(points, voxel_size)
    _, voxel_of_point = np.unique(keys, return_inverse=True)
    voxel_of_point = voxel_of_point.reshape(-1)
    counts = np.bincount(voxel_of_point)
    sums = np.zeros((len(counts), 3))
    for axis in range(3):
        sums[:, axis] = np.bincount(voxel_of_point, weights=points[:, axis])
    return sums / counts[:, None]


def _footprint_extents(points: np.ndarray) -> tuple[float, float]:
    """Long and short horizontal extents along the footprint's principal axes.

    Principal axes keep a crate's size when the row (and so the crate) is at an angle to the
    rover, where axis-aligned extents would grow by up to 40 %.
    """
    planar = points[:, :2] - points[:, :2].mean(axis=0)
    covariance = planar.T @ planar / max(len(planar), 1)
    _, vectors = np.linalg.eigh(covariance)
    projected = planar @ vectors
    low, high = np.percentile(projected, _EXTENT_PERCENTILES, axis=0)
    extents = np.sort(high - low)[::-1]
    return float(extents[0]), float(extents[1])


def clusters(points: np.ndarray, voxel_size: float, minimum_points: int) -> list[np.ndarray]:
    """Points grouped by 26-connected occupied voxels, clusters smaller than minimum dropped."""
    if len(points) < minimum_points:
        return []
    voxel_of_point, voxel_count = _voxel_components(points, voxel_size)
    counts = np.bincount(voxel_of_point, minlength=voxel_count)
    order = np.argsort(voxel_of_point, kind="stable")
    boundaries = np.concatenate(([0], np.cumsum(counts)))
    return [points[order[boundaries[label]:boundaries[label + 1]]]
            for label in np.flatnonzero(counts >= minimum_points)]


def _voxel_components(points: np.ndarray, voxel_size: float) -> tuple[np.ndarray, int]:
    """Component label of each point (labels are 0..count-1) over the occupied voxel grid."""
    keys, strides = _voxel_keys(points, voxel_size)
    voxels, voxel_of_point = np.unique(keys, return_inverse=True)
    sources, targets = [], []
    for offset in _HALF_NEIGHBOURHOOD @ strides:
        neighbour = voxels + offset
        position = np.minimum(np.searchsorted(voxels, neighbour), len(voxels) - 1)
        linked = voxels[position] == neighbour
        sources.append(np.flatnonzero(linked))
        targets.append(position[linked])
    roots = _connected_roots(len(voxels), np.concatenate(sources), np.concatenate(targets))
    _, labels = np.unique(roots, return_inverse=True)
    return labels[voxel_of_point.reshape(-1)], int(labels.max()) + 1


def _voxel_keys(points: np.ndarray, voxel_size: float) -> tuple[np.ndarray, np.ndarray]:
    """One int64 key per point's voxel, and the key strides of the x, y, z cell indices.

    One empty layer of cells on each side means a neighbour offset never wraps to another row.
    """
    cells = np.floor(points / voxel_size).astype(np.int64)
    cells -= cells.min(axis=0) - 1
    dimensions = cells.max(axis=0) + 2
    strides = np.array([dimensions[1] * dimensions[2], dimensions[2], 1], dtype=np.int64)
    return cells @ strides, strides


def _connected_roots(count: int, sources: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Vectorised union-find: hook larger roots onto smaller ones, then jump pointers.

    Every parent index is smaller than its child's, so the forest never forms a cycle; the
    number of rounds grows with the logarithm of a component's diameter, a handful here.
    """
    parent = np.arange(count)
    while True:
        source_roots, target_roots = parent[sources], parent[targets]
        crossing = source_roots != target_roots
        if not np.any(crossing):
            return parent
        low = np.minimum(source_roots[crossing], target_roots[crossing])
        high = np.maximum(source_roots[crossing], target_roots[crossing])
        np.minimum.at(parent, high, low)
        while True:
            jumped = parent[parent]
            if np.array_equal(jumped, parent):
                break
            parent = jumped
