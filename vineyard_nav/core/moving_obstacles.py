"""Moving obstacles: a worker walking toward the path is checked where they will be.

The guard's stop zone is the braking distance to a world that stands still while the rover
brakes. A person stepping into the lane at walking speed moves half a metre in the time a
1.0 m/s rover needs to see them, react and stop, so the guard that checks where the last
view saw them stops too late. The guard therefore follows compact clusters of its obstacle
points from view to view. Each view moves the clusters' past positions by the rover's own
motion, so what is left is the cluster's own motion. A cluster that keeps moving is swept
along its velocity over the time the rover needs to stop, and the guard checks commands
against the swept points too.

Only whole, compact clusters are followed. A canopy row changes its centroid as the view
slides along it; a cluster cut by the edge of the field of view, or by the guard's crop,
shrinks as the rover drives past it; two canopy blobs that join or part jump in size. None
of these move, so a cluster that touches an edge is not followed and a jump in size starts
its track again. Velocities are fitted over a window of views, not from two frames, because
a few centimetres of depth noise at 30 Hz look like a metre per second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vineyard_nav.core.pose import to_frame
from vineyard_nav.core.settings import check_settings, setting

Pose = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class MovingObstacleConfig:
    """What counts as a moving obstacle and how far ahead of time it is checked."""

    enabled: bool = setting(
        True, "Sweep moving obstacles (a worker walking into the lane) along their velocity "
        "over the time the rover needs to stop.")
    cell: float = setting(
        0.1, "Grid cell [m] obstacle points are clustered in: points in touching cells are "
        "one object.", minimum=0.02, maximum=1.0)
    min_points: int = setting(
        10, "Fewest obstacle cells a followed cluster has: a person's legs give dozens at "
        "4 m, a flickering grass tip or a far trunk edge a few.", minimum=1, maximum=10000)
    max_extent: float = setting(
        1.2, "A cluster longer or wider than this [m] (a canopy row) is not followed: its "
        "centroid moves with the view, not with the object.", minimum=0.1, maximum=10.0)
    min_speed: float = setting(
        0.3, "A cluster moving slower than this [m/s] counts as standing: below it, the "
        "centroid noise of static trunks and posts.", minimum=0.0, maximum=5.0)
    max_speed: float = setting(
        2.5, "Fastest object followed [m/s] (a running person); it bounds the association "
        "between views and the swept velocity.", minimum=0.1, maximum=10.0)
    window: float = setting(
        0.5, "Time [s] over which a cluster's velocity is fitted.", minimum=0.05, maximum=5.0)
    min_views: int = setting(
        4, "Views a cluster needs within the window before it counts as moving.",
        minimum=2, maximum=100)
    max_growth: float = setting(
        0.1, "A cluster whose length or width changes more than this [m] from one view to "
        "the next (canopy blobs joining) starts its track again.", minimum=0.0, maximum=5.0)
    min_displacement: float = setting(
        0.15, "Distance [m] a cluster must have moved within the window to count as moving, "
        "so one noisy view does not make it move.", minimum=0.0, maximum=5.0)
    max_prediction: float = setting(
        2.0, "Longest time [s] a moving obstacle is swept ahead.", minimum=0.0, maximum=10.0)

    def validate(self) -> None:
        check_settings(self)


@dataclass(frozen=True, slots=True)
class MovingObstacle:
    """A followed cluster that moves: its points (K, 2) in the view's base_link and its
    velocity (vx, vy) [m/s] in the same frame."""

    points: np.ndarray
    velocity: tuple[float, float]

    @property
    def speed(self) -> float:
        return math.hypot(*self.velocity)

    def swept(self, horizon: float, step: float) -> np.ndarray:
        """(S*K, 2) points: the cluster at every `step` metres of its path over `horizon`
        seconds from the view."""
        if horizon <= 0.0 or not len(self.points):
            return self.points
        count = max(1, min(60, math.ceil(self.speed * horizon / step)))
        times = np.linspace(0.0, horizon, count + 1)
        shift = times[:, None] * np.asarray(self.velocity)[None, :]
        return (self.points[None, :, :] + shift[:, None, :]).reshape(-1, 2)


@dataclass
class _Track:
    times: list[float] = field(default_factory=list)
    centres: list[tuple[float, float]] = field(default_factory=list)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    size: tuple[float, float] = (0.0, 0.0)

    def move(self, motion: Pose) -> None:
        moved = to_frame(np.asarray(self.centres, dtype=float), motion)
        self.centres = [(float(x), float(y)) for x, y in moved[:, :2]]

    def velocity(self, min_views: int) -> tuple[float, float] | None:
        """Least-squares velocity over the track's views (kept within the window by
        `_associate`); None when there are too few or when it is not three standard errors
        from standing (centroid noise)."""
        if len(self.times) < min_views:
            return None
        times = np.asarray(self.times)
        centres = np.asarray(self.centres)
        spread = times - times.mean()
        scale = float(spread @ spread)
        if scale <= 1e-9:
            return None
        centred = centres - centres.mean(axis=0)
        slope = spread @ centred / scale
        if len(times) > 2:
            residual = centred - spread[:, None] * slope[None, :]
            error = math.sqrt(float(np.sum(residual * residual)) / (2 * (len(times) - 2))
                              / scale)
            if math.hypot(*slope) < 3.0 * error:
                return None
        return float(slope[0]), float(slope[1])

    def displacement(self) -> float:
        return math.dist(self.centres[0], self.centres[-1])


def _size(xy: np.ndarray) -> tuple[float, float]:
    extent = xy.max(axis=0) - xy.min(axis=0)
    return float(extent[0]), float(extent[1])


def clusters(points: np.ndarray, cell: float) -> list[np.ndarray]:
    """Index arrays of the points (M, 2+) whose grid cells touch (8-neighbourhood)."""
    if not len(points):
        return []
    cells = np.floor(np.asarray(points)[:, :2] / cell).astype(np.int64)
    key = (cells[:, 0] << 32) + (cells[:, 1] & 0xFFFFFFFF)
    unique, inverse = np.unique(key, return_inverse=True)
    inverse = inverse.reshape(-1)
    occupied = np.column_stack([unique >> 32, unique & 0xFFFFFFFF]).astype(np.int64)
    occupied[:, 1] = np.where(occupied[:, 1] >= 1 << 31, occupied[:, 1] - (1 << 32),
                              occupied[:, 1])
    first, second = [], []
    for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
        neighbour = ((occupied[:, 0] + dx) << 32) + ((occupied[:, 1] + dy) & 0xFFFFFFFF)
        position = np.searchsorted(unique, neighbour)
        found = position < len(unique)
        found[found] = unique[position[found]] == neighbour[found]
        first.append(np.flatnonzero(found))
        second.append(position[found])
    a, b = np.concatenate(first), np.concatenate(second)
    labels = np.arange(len(unique))
    while len(a):
        low = np.minimum(labels[a], labels[b])
        before = labels.copy()
        np.minimum.at(labels, a, low)
        np.minimum.at(labels, b, low)
        labels = labels[labels]  # pointer jumping: a chain of cells settles in log steps
        if np.array_equal(labels, before):
            break
    point_labels = labels[inverse]
    order = np.argsort(point_labels, kind="stable")
    boundaries = np.flatnonzero(np.diff(point_labels[order])) + 1
    return np.split(order, boundaries)


class MovingObstacleTracker:
    """Follows compact obstacle clusters from view to view; `update` returns those moving."""

    def __init__(self, config: MovingObstacleConfig | None = None) -> None:
        self.config = config or MovingObstacleConfig()
        self.config.validate()
        self._tracks: list[_Track] = []
        self._stamp: float | None = None

    def reset(self) -> None:
        self._tracks = []
        self._stamp = None

    def update(self, points: np.ndarray, stamp: float, motion: Pose | None,
               truncated: np.ndarray | None = None) -> tuple[MovingObstacle, ...]:
        """Take one view's obstacle points (M, 2+) in base_link at `stamp`, the rover's
        motion since the previous view (None: unknown, every track restarts) and which
        points lie at an edge of what the view can show (M,) (None: none do)."""
        config = self.config
        if not config.enabled:
            return ()
        previous = self._stamp
        if motion is None or previous is None or not previous < stamp <= previous + 1.0:
            self._tracks = []
        else:
            for track in self._tracks:
                track.move(motion)
        elapsed = stamp - previous if previous is not None and stamp > previous else 0.0
        self._stamp = stamp
        compact = []
        for members in clusters(points, config.cell):
            if len(members) < config.min_points or (
                    truncated is not None and np.any(truncated[members])):
                continue
            xy = np.asarray(points)[members, :2]
            low, high = xy.min(axis=0), xy.max(axis=0)
            if np.all(high - low <= config.max_extent):
                compact.append(xy)
        self._tracks = self._associate(compact, stamp, elapsed)
        moving = []
        for track in self._tracks:
            velocity = track.velocity(config.min_views)
            if velocity is None:
                continue
            speed = math.hypot(*velocity)
            if speed < config.min_speed or track.displacement() < \
                    config.min_displacement:
                continue
            if speed > config.max_speed:
                velocity = (velocity[0] * config.max_speed / speed,
                            velocity[1] * config.max_speed / speed)
            moving.append(MovingObstacle(track.points, velocity))
        return tuple(moving)

    def _associate(self, compact: list[np.ndarray], stamp: float,
                   elapsed: float) -> list[_Track]:
        """Each cluster continues the nearest unclaimed track within reach, else starts one."""
        config = self.config
        reach = 0.5 * config.max_extent + config.max_speed * elapsed
        centres = np.asarray([xy.mean(axis=0) for xy in compact]).reshape(-1, 2)
        tracks = []
        claimed = np.zeros(len(centres), dtype=bool)
        if len(self._tracks) and len(centres):
            last = np.asarray([track.centres[-1] for track in self._tracks])
            distance = np.linalg.norm(centres[:, None, :] - last[None, :, :], axis=2)
            taken = np.zeros(len(last), dtype=bool)
            for flat in np.argsort(distance, axis=None):
                index, which = divmod(int(flat), len(last))
                if distance[index, which] > reach:
                    break
                if claimed[index] or taken[which]:
                    continue
                claimed[index] = taken[which] = True
                track = self._tracks[which]
                size = _size(compact[index])
                if max(abs(size[0] - track.size[0]), abs(size[1] - track.size[1])) > \
                        config.max_growth:
                    track.times, track.centres = [], []
                track.size = size
                track.times.append(stamp)
                track.centres.append((float(centres[index, 0]), float(centres[index, 1])))
                track.points = compact[index]
                while stamp - track.times[0] > config.window + 1e-9:
                    track.times.pop(0)
                    track.centres.pop(0)
                tracks.append(track)
        for index in np.flatnonzero(~claimed):
            centre = (float(centres[index, 0]), float(centres[index, 1]))
            tracks.append(_Track([stamp], [centre], compact[index], _size(compact[index])))
        return tracks
