"""Porosity: low vegetation the sensor's rays see through, whatever its colour.

Dry weeds and straw are yellow-brown: their excess-green index is that of a wooden crate, so
the colour test (core.vegetation) keeps them as obstacles and a rover honouring them stands
in front of the first dry tuft. Their geometry gives them away instead. A solid object (a
crate, a post, a person's legs, a trunk) ends every ray that meets it: inside its silhouette
every return comes from the object itself. A plant is blades and stems with gaps between
them: rays inside its silhouette come back from the ground and the rows behind it.

So each cluster of low obstacle columns gets its silhouette, elevation row by elevation row
as seen from the sensor: the azimuth interval between its outermost returns in that row.
Its porosity is the share of the frame's returns inside the silhouette that come from
farther than the cluster's farthest return in that row (by a margin for depth noise). The
silhouette is bounded by the cluster's own outermost returns, so a thin stake has no rays
beside it inside its silhouette and is solid however thin it is; a ray that grazes the edge
of a crate lies outside the crate's silhouette and does not count for it.
"""

from __future__ import annotations

import math

import numpy as np

from vineyard_nav.core.pose import to_frame

# Elevation rows of the silhouette [deg]: about two camera pixel rows at 424x240, and finer
# than a VLP-16's 2 degree channels, so each row holds one ring.
ROW_DEGREES = 0.5
# A silhouette row wider than this [rad] in azimuth wraps around behind a lidar (or is a
# cluster the rover stands in): no verdict, the cluster stays solid.
WIDEST_ROW = math.pi / 2.0
# Fewest returns inside a silhouette for a verdict. A low cluster with fewer is tiny: at the
# guard's range at most a few square centimetres of face (a grass tip, a speck of noise),
# too small to be an object the rover can hit; it is dropped, but never remembered as porous.
MIN_SILHOUETTE_RETURNS = 12
# The row fitter's minimum: the NMPC keeps R from what it is given, so a low cluster it gets
# must be judged solid on enough returns; weeds 3-4 m ahead give 15-25 and would stop it in
# front of a lane of them, a 0.3 m box there about 200. The guard, not the planner, stops
# the rover for anything nearer (with MIN_SILHOUETTE_RETURNS). Re-measured by
# `pytest -q test/unit/test_porosity.py` and the eval's gappy and straight families.
PLANNING_MIN_RETURNS = 40


def column_clusters(cell_x: np.ndarray, cell_y: np.ndarray) -> tuple[np.ndarray, int]:
    """Labels 0..K-1 of 8-connected clusters of integer grid columns, and K.

    Minimum labels spread over a dense grid spanning the columns (a guard's or a row fitter's
    few metres at 5 cm), with pointer jumping so a long strip of cover crop settles in a few
    passes instead of one pass per cell.
    """
    if not len(cell_x):
        return np.zeros(0, dtype=np.int64), 0
    x = np.asarray(cell_x, np.int64) - int(np.min(cell_x)) + 1
    y = np.asarray(cell_y, np.int64) - int(np.min(cell_y)) + 1
    shape = (int(x.max()) + 2, int(y.max()) + 2)
    big = len(x)
    grid = np.full(shape, big, dtype=np.int64)  # the border stays empty: roll wraps onto it
    labels = np.arange(len(x))
    while True:
        grid[x, y] = labels
        spread = grid.copy()
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                if dx or dy:
                    shifted = np.roll(np.roll(grid, dx, axis=0), dy, axis=1)
                    np.minimum(spread, shifted, out=spread)
        new = spread[x, y]
        new = new[new]  # pointer jumping: a label's own label
        if np.array_equal(new, labels):
            break
        labels = new
    _, dense = np.unique(labels, return_inverse=True)
    dense = dense.reshape(-1)
    return dense, int(dense.max()) + 1


def silhouette_porosity(frame: np.ndarray, origin: np.ndarray, members: np.ndarray,
                        clusters: int, margin: float,
                        min_returns: int = MIN_SILHOUETTE_RETURNS
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Per cluster, the share of the frame's returns inside its silhouette that come from
    behind it (NaN: no verdict, too few returns or a silhouette wrapping around), and
    whether it is tiny (fewer than min_returns returns, not wrapping around).

    frame: (3, N) every valid return of the frame, in any frame with z up (the levelled
    rover frame); origin: the sensor's position in it; members: (N,) the cluster of each
    return, -1 for returns in no cluster; margin [m]: how much farther than the cluster's
    farthest return in a row a return must be to have passed through it.
    """
    share = np.full(clusters, np.nan)
    members = np.asarray(members).reshape(-1)
    if not clusters or not np.any(members >= 0):
        return share, np.zeros(clusters, dtype=bool)
    relative = np.asarray(frame, np.float64) - np.asarray(origin, np.float64).reshape(3, 1)
    horizontal = np.hypot(relative[0], relative[1])
    distance = np.hypot(horizontal, relative[2])
    azimuth = np.arctan2(relative[1], relative[0])
    row = np.floor(np.degrees(np.arctan2(relative[2], horizontal)) / ROW_DEGREES)
    row = row.astype(np.int64)
    # One sorted key over (row, azimuth): a row's interval is a contiguous run of it.
    span = 8.0  # > 2 pi: rows never overlap in the key
    key = row * span + (azimuth + math.pi)
    order = np.argsort(key)
    sorted_key = key[order]

    member = np.flatnonzero(members >= 0)
    rows_of_members = row[member]
    row_low = int(rows_of_members.min())
    pair = members[member] * (int(rows_of_members.max()) - row_low + 1) + (
        rows_of_members - row_low)
    pairs, inverse = np.unique(pair, return_inverse=True)
    inverse = inverse.reshape(-1)
    low = np.full(len(pairs), np.inf)
    high = np.full(len(pairs), -np.inf)
    farthest = np.full(len(pairs), -np.inf)
    np.minimum.at(low, inverse, azimuth[member])
    np.maximum.at(high, inverse, azimuth[member])
    np.maximum.at(farthest, inverse, distance[member])
    pair_cluster = np.zeros(len(pairs), dtype=np.int64)
    pair_cluster[inverse] = members[member]
    pair_row = np.zeros(len(pairs), dtype=np.int64)
    pair_row[inverse] = rows_of_members

    wrapped = np.zeros(clusters, dtype=bool)
    wrapped[pair_cluster[high - low > WIDEST_ROW]] = True
    base = pair_row * span + math.pi
    first = np.searchsorted(sorted_key, base + low, side="left")
    last = np.searchsorted(sorted_key, base + high, side="right")
    lengths = last - first
    total = np.bincount(pair_cluster, weights=lengths, minlength=clusters)
    owner = np.repeat(np.arange(len(pairs)), lengths)
    starts = np.repeat(first - np.cumsum(lengths) + lengths, lengths)
    inside = order[starts + np.arange(len(owner))]
    behind = distance[inside] > farthest[owner] + margin
    passed = np.bincount(pair_cluster[owner], weights=behind, minlength=clusters)
    verdict = (total >= min_returns) & ~wrapped
    share[verdict] = passed[verdict] / total[verdict]
    return share, (total < min_returns) & ~wrapped


def porous_vegetation(columns: tuple[np.ndarray, np.ndarray], heights: np.ndarray,
                      obstacle: np.ndarray, point_voxel: np.ndarray, frame: np.ndarray,
                      origin: np.ndarray, max_height: float, threshold: float,
                      margin: float = 0.1, remembered: np.ndarray | None = None,
                      min_returns: int = MIN_SILHOUETTE_RETURNS
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Which voxels belong to low clusters the rays see through (porous vegetation).

    columns: the (x, y) grid cell of each voxel; heights: its z above the ground; obstacle:
    which voxels are obstacles (enough points); point_voxel: (N,) the voxel of each return
    of frame (3, N), -1 outside every voxel; origin: the sensor in the same frame. A column
    is low when all its obstacle voxels lie below max_height; clusters of low columns with a
    porosity of at least threshold are dropped whole, and only their obstacle voxels are
    reported. A cluster with a tall column in it (a post, a trunk, the canopy) is not low.
    remembered: per voxel, whether its column was porous in an earlier frame (PorousColumns);
    such a voxel in a low column is dropped too.

    Returns (dropped, porous now): the voxels to drop (porous, tiny or remembered porous),
    and those of this frame's porous clusters (the ones to remember).
    """
    count = len(heights)
    drop = np.zeros(count, dtype=bool)
    if not count or threshold > 1.0:
        return drop, drop
    cell_x, cell_y = (np.asarray(c, np.int64) for c in columns)
    cell = (cell_x << 32) | (cell_y & 0xFFFFFFFF)
    cells, column_of = np.unique(cell, return_inverse=True)
    column_of = column_of.reshape(-1)
    tall = np.bincount(column_of, weights=obstacle & (heights >= max_height),
                       minlength=len(cells)) > 0
    seen = np.bincount(column_of, weights=obstacle, minlength=len(cells)) > 0
    low = seen & ~tall
    if not np.any(low):
        return drop, drop
    low_index = np.flatnonzero(low)
    labels, clusters = column_clusters(cells[low_index] >> 32,
                                       (cells[low_index] & 0xFFFFFFFF).astype(np.int32))
    cluster_of_column = np.full(len(cells), -1, dtype=np.int64)
    cluster_of_column[low_index] = labels
    cluster_of_voxel = cluster_of_column[column_of]
    point_voxel = np.asarray(point_voxel, np.int64).reshape(-1)
    members = np.where(point_voxel >= 0, cluster_of_voxel[np.maximum(point_voxel, 0)], -1)
    share, tiny = silhouette_porosity(frame, origin, members, clusters, margin, min_returns)
    porous = np.nan_to_num(share, nan=-1.0) >= threshold
    in_low = obstacle & (cluster_of_voxel >= 0)
    cluster = np.maximum(cluster_of_voxel, 0)
    now = in_low & porous[cluster]
    dropped = now | (in_low & tiny[cluster])
    if remembered is not None:
        dropped |= in_low & np.asarray(remembered, bool)
    return dropped, now


class PorousColumns:
    """Columns found porous in recent frames, moved with the rover's motion.

    A weed the rover comes close to fills the view's lower edge: no return passes it any
    more and its silhouette looks solid, and once under the camera it is remembered as an
    obstacle right at the bumper. Its columns were seen through from further away, so a low
    column near one found porous within the last `travel_limit` metres is still vegetation.
    A person, a post or a trunk is never low, so it is never covered by this.
    """

    def __init__(self, reach: float, travel_limit: float) -> None:
        self.reach = reach
        self.travel_limit = travel_limit
        self.points = np.zeros((0, 2))
        self.travel = np.zeros(0)

    def move(self, motion: tuple[float, float, float] | None) -> None:
        """Carry the columns into the rover's new frame (motion: its pose now in the
        previous frame; None, unknown: forget them)."""
        if motion is None or not len(self.points):
            self.points, self.travel = np.zeros((0, 2)), np.zeros(0)
            return
        travel = self.travel + math.hypot(motion[0], motion[1])
        keep = travel <= self.travel_limit
        self.points, self.travel = to_frame(self.points, motion)[keep], travel[keep]

    def covers(self, xy: np.ndarray) -> np.ndarray:
        """Which (K, 2) column centres lie within reach of a remembered porous column."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        if not len(self.points) or not len(xy):
            return np.zeros(len(xy), dtype=bool)
        near = np.abs(xy[:, None, :] - self.points[None, :, :]).max(axis=2) <= self.reach
        return near.any(axis=1)

    def add(self, xy: np.ndarray) -> None:
        """Remember these column centres (K, 2) as porous, once per cell."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        points = np.concatenate([xy, self.points])
        travel = np.concatenate([np.zeros(len(xy)), self.travel])
        cells = np.floor(points / self.reach).astype(np.int64)
        first = np.sort(np.unique(cells, axis=0, return_index=True)[1])
        self.points, self.travel = points[first], travel[first]
