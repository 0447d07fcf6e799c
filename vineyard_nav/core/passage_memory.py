"""A blocked lane, once seen, stays blocked until frames see the place empty.

The passage test (core.nmpc_passage) judges one step's points. At a ragged row end those
points flicker: the row detector loses a crate for a few frames while its border fits
change, and a rover turned on the spot by a realignment sees the crate at the edge of its
view. Each such step used to reopen the lane, and the NMPC accelerated toward the crate or
planned past it. The memory keeps the blocking chain's points in the lane's frame (along the
middle line from the rover's foot on it, and across it) and adds them to every step's points
before the test:

- the rover's turn and its offset from the lane are in the tracked borders themselves (the
  row follower moves them with the odometry, across frames without a row too), so a turn on
  the spot moves the chain exactly as it moves the lane;
- the travel along the lane is dead-reckoned from the command applied since the last step,
  as core.obstacle_memory moves its points;
- a reset of the NMPC (a frame without a row, another controller driving) keeps the chain:
  only evidence clears it, that is CLEAR_AFTER seconds of steps whose points show nothing
  within rho of the remembered points in the camera's view, or the rover having passed it
  or being far from it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from vineyard_nav.core.geometry import Lane
from vineyard_nav.core.nmpc_config import NmpcConfig
from vineyard_nav.core.nmpc_passage import LaneFrame, Passage, find_passage
from vineyard_nav.core.pose import integrate_pose

# Seconds of steps that must see the remembered place empty before the chain is dropped.
# It trades the wait after a worker steps aside against the row detector losing a crate
# for a few frames at a ragged row end (lock-step, crate_in_headland at 1.0 m/s: up to
# about a second); re-measure with
# `python -m vineyard_nav.tools.evaluation.lockstep --scenarios crate_in_headland
#  person_steps_out --seeds 3 --speed 1.0`.
CLEAR_AFTER = 1.5
# Where a step's points are evidence about a remembered point: the depth camera's view
# (D455: 87 deg wide, minimum range about 0.4 m) well inside its edges, and not so far
# that the row detector's obstacle range ends before it.
VIEW_HALF_ANGLE = math.radians(35.0)
VIEW_RANGE = (0.6, 4.0)
# A remembered point with a step's point this near [m] (two voxels) is seen again; once
# this share of those in view is, the step's own points judge the lane.
SEEN_REACH = 0.1
SEEN_SHARE = 0.75
# A chain farther than this from the rover [m] is not the one in front of it any more.
FORGET_DISTANCE = 5.0


class PassageMemory:
    """The last blocking chain, in lane coordinates, and how long its place has looked empty."""

    def __init__(self, config: NmpcConfig) -> None:
        self.config = config
        self.forget()

    def forget(self) -> None:
        self.chain = np.zeros((0, 2))  # (along, across) [m]
        self.empty_for = 0.0  # seconds of steps that saw the remembered place empty
        self._along: np.ndarray | None = None  # the lane direction at the last step
        self._seen_open = False  # the last step saw the remembered chain leave a passage

    @property
    def holding(self) -> bool:
        return bool(len(self.chain))

    def recalled(self, borders: Lane) -> np.ndarray:
        """(K, 2) the remembered chain in the rover frame of `borders`."""
        return LaneFrame.of(borders).to_rover(self.chain)

    def update(self, points: np.ndarray, observed: np.ndarray, row_borders: Lane | None,
               bend: float, applied: Sequence[float], elapsed: float) -> Passage:
        """The passage test on this step's points plus the remembered chain.

        points: the (M, 2) reachable obstacle points the test runs on; observed: every
        obstacle point of the step (the evidence that a remembered place is empty);
        applied, elapsed: the command since the last step and for how long [s].
        """
        if row_borders is None:  # no lane to hold the chain in: keep it for the next one
            return find_passage(self.config, points, None, bend)
        frame = LaneFrame.of(row_borders)
        if self.holding:
            self._move(frame, applied, elapsed)
        self._along = frame.along
        seen = find_passage(self.config, points, row_borders, bend)
        if seen.blocked and seen.chain is not None:  # the chain as this step sees it
            self.chain, self.empty_for = frame.to_lane(seen.chain), 0.0
            return seen
        if not self.holding:
            return seen
        remembered = frame.to_rover(self.chain)
        self._weigh(remembered, np.asarray(observed, dtype=float).reshape(-1, 2), elapsed)
        if not self.holding or self._seen_open:
            return seen
        return find_passage(self.config, np.vstack((points, remembered)), row_borders, bend)

    def _move(self, frame: LaneFrame, applied: Sequence[float], elapsed: float) -> None:
        """Dead-reckon the rover's travel along the lane; drop a chain passed or far off."""
        along = self._along if self._along is not None else frame.along
        x, y, _ = integrate_pose((0.0, 0.0, 0.0), float(applied[0]), float(applied[1]),
                                 max(float(elapsed), 0.0))
        self.chain = self.chain - np.array([x * along[0] + y * along[1], 0.0])
        behind = self.chain[:, 0].max() < min(self.config.circle_offsets) - \
            self.config.obstacle_radius
        far = np.hypot(self.chain[:, 0], self.chain[:, 1]).min() > FORGET_DISTANCE
        if behind or far:
            self.forget()

    def _weigh(self, remembered: np.ndarray, observed: np.ndarray, elapsed: float) -> None:
        """Count the time the remembered points in view have had no point near them; any
        point near one of them is the chain still there."""
        distance = np.hypot(remembered[:, 0], remembered[:, 1])
        bearing = np.abs(np.arctan2(remembered[:, 1], remembered[:, 0]))
        in_view = ((bearing <= VIEW_HALF_ANGLE) & (distance >= VIEW_RANGE[0])
                   & (distance <= VIEW_RANGE[1]))
        if len(observed):
            gaps = np.linalg.norm(remembered[:, None, :] - observed[None, :, :], axis=2)
            occupied = gaps.min(axis=1) < SEEN_REACH
        else:
            occupied = np.zeros(len(remembered), dtype=bool)
        # Nearly all of the remembered place in view seen again, and the step's own points leave
        # a passage: the obstacle is in full view and the rover fits beside it (a box at the
        # side of the row whose chain with the canopy lasted a frame). A few points seen is
        # a detector losing the rest, and keeps the chain.
        seen = np.count_nonzero(in_view)
        self._seen_open = bool(seen and np.count_nonzero(occupied & in_view) >= SEEN_SHARE * seen)
        if self._seen_open:
            self.forget()
        elif np.any(occupied):
            self.empty_for = 0.0
        elif np.any(in_view):
            self.empty_for += max(float(elapsed), 0.0)
            if self.empty_for >= CLEAR_AFTER:
                self.forget()
