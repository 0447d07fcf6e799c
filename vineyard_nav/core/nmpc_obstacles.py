"""Which obstacle points reach the NMPC, and where: the per-stage selection that feeds the
problem's obstacle constraints (core.nmpc_problem) and the distances the controller checks
every answer against (core.nmpc_controller).

The problem has a fixed number of obstacle slots per stage, so the points are ranked per
stage by their distance to that stage's footprint circles and the nearest ones, spread over
a face rather than stacked on one voxel column, fill the slots. Points no plan of the
horizon can come near are dropped first, and each x, y enters once.
"""

from __future__ import annotations

import numpy as np

from vineyard_nav.core.nmpc_config import NmpcConfig, VelocityLimits
from vineyard_nav.core.unicycle import ORIGIN_STATE, STATE_SIZE

# Unused obstacle slots sit this far behind the rover: out of reach of any plan, yet close
# enough that their constraint gradients (2 * distance) do not distort IPOPT's scaling.
PARKED_OBSTACLE = (-50.0, 0.0)
ORIGIN_STATE_ROW = np.array([ORIGIN_STATE], dtype=float)
# Least spacing between the points one stage constrains, as a share of the obstacle radius R
# (5 cm at 0.3 m, the obstacle voxels' pitch): the slots spread over a box face instead of
# stacking on one voxel column.
SELECTION_SPACING_SHARE = 1.0 / 6.0
# A circle that touches the gap between two constrained points 2 s apart reaches s^2 / (2 R)
# past R toward the points in it (the chord's depth): the constrained points keep R plus
# that depth, so every point of a sampled face keeps R (R / 72, 4 mm at 0.3 m).
SELECTION_DEPTH_SHARE = SELECTION_SPACING_SHARE**2 / 2.0


def horizon_reach(config: NmpcConfig, limits: VelocityLimits) -> float:
    """How far from base_link a point can matter to any plan of this horizon [m]."""
    return (
        limits.linear_reach * config.horizon * config.time_step
        + config.obstacle_radius
        + max(abs(offset) for offset in config.circle_offsets)
        + config.obstacle_reach_margin
    )


def reachable_points(config: NmpcConfig, points: np.ndarray, limits: VelocityLimits
                     ) -> np.ndarray:
    """(M, 2) points without those no plan can come near, each x, y once (only in our
    selective setup): a voxel column arrives as one point per height, and every copy
    costs the selection and the checks against every point without constraining more."""
    points = points.reshape(-1, 2).astype(float)
    if not config.select_obstacles or not len(points):
        return points
    reach = horizon_reach(config, limits)
    near = points[np.einsum("ij,ij->i", points, points) <= reach**2]
    _, first = np.unique(near, axis=0, return_index=True)
    return near[np.sort(first)]


def circle_centres(states: np.ndarray, offsets: tuple[float, ...]) -> np.ndarray:
    """(S * C, 2) footprint circle centres of (S, 4) states, stage-major."""
    states = np.asarray(states, float).reshape(-1, STATE_SIZE)
    cosine = states[:, 2] ** 2 - states[:, 3] ** 2
    sine = 2.0 * states[:, 2] * states[:, 3]
    offsets = np.asarray(offsets)
    x = states[:, 0:1] + offsets[None, :] * cosine[:, None]
    y = states[:, 1:2] + offsets[None, :] * sine[:, None]
    return np.stack([x.ravel(), y.ravel()], axis=1)


def squared_distances(positions: np.ndarray, points: np.ndarray) -> np.ndarray:
    difference = positions[:, None, :] - points[None, :, :]
    return np.einsum("ijk,ijk->ij", difference, difference)


def footprint_distances(config: NmpcConfig, states: np.ndarray, points: np.ndarray
                        ) -> np.ndarray:
    """(S, M) squared distance from each stage's nearest footprint circle to each point."""
    distances = squared_distances(circle_centres(states, config.circle_offsets), points)
    return distances.reshape(len(states), config.footprint_circles, -1).min(axis=1)


def obstacle_radii(config: NmpcConfig, points: np.ndarray, depth: float = 0.0) -> np.ndarray:
    """Squared clearance per point: (rho + depth)^2, or the current distance^2 if already
    inside it.

    A point already closer than the obstacle radius (a plant brushing the side) would make
    every plan infeasible with the paper's constraint; "get no closer" keeps the rover able
    to move away from it instead of stopping for good. depth: the extra clearance a
    constrained point keeps for the unconstrained ones beside it (SELECTION_DEPTH_SHARE).
    """
    radius_squared = (config.obstacle_radius + depth) ** 2
    if not len(points):
        return np.zeros(0)
    current = np.min(squared_distances(circle_centres(ORIGIN_STATE_ROW, config.circle_offsets),
                                       points), axis=0)
    return np.minimum(radius_squared, 0.999 * current)


def select_obstacles(config: NmpcConfig, points: np.ndarray, radii: np.ndarray,
                     states: np.ndarray, other_states: np.ndarray | None = None
                     ) -> np.ndarray:
    """(N * K * 3) obstacle parameters: per stage the K points nearest its footprint.

    other_states (N, 4), if given, rank points by distance to the nearer of the two
    trajectories, so a re-solve keeps the points that mattered to both.
    """
    horizon, slots = config.horizon, config.obstacles_per_stage
    parameters = np.empty((horizon, slots, 3))
    parameters[:, :, 0:2] = PARKED_OBSTACLE
    parameters[:, :, 2] = config.obstacle_radius**2
    if slots == 0 or not len(points):
        return parameters.ravel()
    if not config.select_obstacles:
        count = min(slots, len(points))
        parameters[:, :count, 0:2] = points[:count]
        parameters[:, :count, 2] = radii[:count]
        return parameters.ravel()
    distances = footprint_distances(config, states, points)
    if other_states is not None:
        distances = np.minimum(distances, footprint_distances(config, other_states, points))
    count = min(slots, len(points))
    nearest = spread_nearest(distances, points, count,
                             SELECTION_SPACING_SHARE * config.obstacle_radius)
    # Order slots by distance so the shifted duals of slot j meet a similar point.
    order = np.take_along_axis(distances, nearest, axis=1).argsort(axis=1)
    nearest = np.take_along_axis(nearest, order, axis=1)
    parameters[:, :count, 0:2] = points[nearest]
    parameters[:, :count, 2] = radii[nearest]
    return parameters.ravel()


def spread_nearest(distances: np.ndarray, points: np.ndarray, count: int, spacing: float
                   ) -> np.ndarray:
    """(S, count) point indices per stage: nearest first, each further than `spacing` from
    those the stage already holds while such points remain, then the nearest left.

    The K plain nearest points of a box face are a few centimetres apart (a voxel column
    gives the same x, y at every height): a plan then clears them by sliding beside them
    into the unselected rest of the face, the recheck finds it inside the box, and the step
    ends in a stop, every step, so the rover stands before an obstacle it has room to
    approach. Spread over the face, the K slots bound the whole of it.
    """
    stages = distances.shape[0]
    rows = np.arange(stages)
    left = np.array(distances, dtype=float)
    open_ = np.ones_like(left, dtype=bool)
    chosen = np.empty((stages, count), dtype=int)
    for slot in range(count):
        pick = np.argmin(np.where(open_, left, np.inf), axis=1)
        closed = ~open_[rows, pick]
        if np.any(closed):  # no point beyond the spacing left: the nearest not yet chosen
            pick[closed] = np.argmin(left[closed], axis=1)
        chosen[:, slot] = pick
        left[rows, pick] = np.inf
        offsets = points[None, :, :] - points[pick][:, None, :]
        open_ &= np.einsum("ijk,ijk->ij", offsets, offsets) > spacing * spacing
    return chosen
