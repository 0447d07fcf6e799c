"""Obstacle evidence: single-frame spikes wait, persistent and standing obstacles pass."""

from __future__ import annotations

import numpy as np
import pytest

from vineyard_nav.core.geometry import Lane, Line, RowStatus
from vineyard_nav.core.obstacle_evidence import ObstacleEvidence, ObstacleEvidenceConfig
from vineyard_nav.core.row_fitting import RowFitResult

STILL = (0.0, 0.0, 0.0)
STEP = (0.027, 0.0, 0.0)  # 0.4 m/s at 15 Hz


def block(x: float, y: float, low: float, high: float, side: float = 0.1,
          step: float = 0.05) -> np.ndarray:
    """Voxel centres of an upright block of side `side` between two heights."""
    grid = np.arange(0.0, side, step) + 0.5 * step
    z = np.arange(low, high + 1e-9, step)
    xs, ys, zs = np.meshgrid(x + grid, y + grid, z, indexing="ij")
    return np.column_stack([xs.ravel(), ys.ravel(), zs.ravel()])


def test_a_single_frame_spike_never_reaches_the_nmpc():
    evidence = ObstacleEvidence()
    spike = np.array([[2.0, 0.1, 0.6], [2.02, 0.1, 0.65]])  # a noisy return mid-air
    assert len(evidence.update(spike, STILL)) == 0
    for _ in range(5):
        assert len(evidence.update(np.zeros((0, 3)), STEP)) == 0


def test_a_hanging_cane_waits_for_persistence_then_enters():
    evidence = ObstacleEvidence()
    cane = block(2.0, 0.3, 0.6, 1.4)
    seen = [len(evidence.update(cane, STILL)) for _ in range(4)]
    assert seen[:2] == [0, 0] and seen[2] > 0 and seen[3] > 0


def test_a_box_standing_on_the_ground_enters_at_once():
    evidence = ObstacleEvidence()
    box = block(3.0, 0.2, 0.15, 0.4, side=0.3)
    assert len(evidence.update(box, STILL)) == len(box)


def test_legs_enter_at_once():
    evidence = ObstacleEvidence()
    legs = np.vstack([block(2.5, 0.1, 0.15, 0.9), block(2.5, -0.2, 0.15, 0.9)])
    assert len(evidence.update(legs, STILL)) == len(legs)


def test_grass_tips_at_new_places_every_frame_stay_out():
    rng = np.random.default_rng(0)
    evidence = ObstacleEvidence()
    passed, total = 0, 0
    for _ in range(30):
        tips = np.column_stack([rng.uniform(1.0, 5.0, 6), rng.uniform(-0.4, 0.4, 6),
                                rng.uniform(0.15, 0.25, 6)])
        passed += len(evidence.update(tips, STEP))
        total += len(tips)
    assert passed <= 0.05 * total  # only where chance puts tips in one cell three times


def test_a_persistent_low_object_is_followed_through_the_rover_motion():
    evidence = ObstacleEvidence()
    stone = block(3.0, 0.0, 0.15, 0.2)  # too low to stand tall
    outputs = []
    for frame in range(6):
        moved = stone - np.array([STEP[0] * frame, 0.0, 0.0])
        outputs.append(len(evidence.update(moved, STEP if frame else STILL)))
    assert outputs[:2] == [0, 0] and all(count > 0 for count in outputs[2:])


def test_a_confirmed_cell_holds_its_point_through_a_missed_frame():
    evidence = ObstacleEvidence()
    cane = block(2.0, 0.3, 0.6, 1.0)
    for _ in range(4):
        evidence.update(cane, STILL)
    held = evidence.update(np.zeros((0, 3)), STILL)
    assert 0 < len(held) <= 4
    assert np.all(np.abs(held[:, 0] - 2.05) < 0.1)


def test_unknown_motion_forgets_the_history():
    evidence = ObstacleEvidence()
    cane = block(2.0, 0.3, 0.6, 1.0)
    for _ in range(3):
        evidence.update(cane, STILL)
    assert len(evidence.update(cane, None)) == 0


def test_disabled_passes_everything():
    evidence = ObstacleEvidence(ObstacleEvidenceConfig(enabled=False))
    spike = np.array([[2.0, 0.1, 0.6]])
    assert len(evidence.update(spike, STILL)) == 1


def test_confirm_frames_beyond_the_history_is_refused():
    with pytest.raises(ValueError, match="confirm_frames"):
        ObstacleEvidenceConfig(history_frames=3, confirm_frames=4).validate()


def test_the_result_keeps_only_confirmed_points_and_counts_the_rest():
    lane = Lane(Line(0.0, 0.45), Line(0.0, -0.45))
    spike = np.array([[2.0, 0.1, 0.6]])
    result = RowFitResult(RowStatus.OK, left_border=lane.left, right_border=lane.right,
                          lane=lane, obstacle_points=spike)
    confirmed = ObstacleEvidence().confirmed(result, STILL)
    assert len(confirmed.obstacle_points) == 0
    assert confirmed.stage_counts["unconfirmed_obstacles"] == 1
