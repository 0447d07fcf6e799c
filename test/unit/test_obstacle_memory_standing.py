"""The row detector's obstacle memory lets go of what it cannot check once the rover has
stood before it long enough (a worker who walked away while inside the camera's minimum
range), and keeps it while the rover passes."""

from __future__ import annotations

import numpy as np
import pytest

from vineyard_nav.core.obstacle_memory import ObstacleMemory, ObstacleMemoryConfig
from vineyard_nav.core.transforms import CameraMount

MOUNT = CameraMount()
# Legs 0.45 m ahead of base_link: inside the D455's minimum range, never visible again.
LEGS = np.array([[0.45, y, z] for y in (-0.1, 0.1) for z in (0.2, 0.35, 0.5)])
FRAME = 1.0 / 15.0


def test_a_worker_lost_up_close_is_forgotten_after_the_rover_stood_before_them():
    memory = ObstacleMemory(MOUNT.matrix(), ObstacleMemoryConfig(max_standing=3.0))
    assert not memory.visible(LEGS).any()
    memory.update(LEGS, (0.0, 0.0, 0.0), stamp=0.0)
    kept = []
    for frame in range(1, 60):  # four seconds standing, the legs never in view
        kept.append(len(memory.update(np.zeros((0, 3)), (0.0, 0.0, 0.0),
                                      stamp=frame * FRAME)))
    assert kept[int(2.5 / FRAME)] == len(LEGS)  # still remembered after 2.5 s
    assert kept[-1] == 0


def test_passing_an_obstacle_slowly_keeps_it_however_long_the_pass_takes():
    memory = ObstacleMemory(MOUNT.matrix(), ObstacleMemoryConfig(max_standing=3.0))
    memory.update(LEGS, (0.0, 0.0, 0.0), stamp=0.0)
    step = 0.1 * FRAME  # 0.1 m/s, above standing_speed
    for frame in range(1, 6 * 15):  # six seconds: 0.6 m, the legs now beside the rover
        out = memory.update(np.zeros((0, 3)), (step, 0.0, 0.0), stamp=frame * FRAME)
    assert len(out) == len(LEGS)
    np.testing.assert_allclose(out[:, 0], LEGS[:, 0] - step * (6 * 15 - 1), atol=1e-6)


def test_without_stamps_time_standing_is_not_counted():
    memory = ObstacleMemory(MOUNT.matrix(), ObstacleMemoryConfig(max_standing=0.1))
    memory.update(LEGS, (0.0, 0.0, 0.0))
    for _ in range(100):
        out = memory.update(np.zeros((0, 3)), (0.0, 0.0, 0.0))
    assert len(out) == len(LEGS)


@pytest.mark.parametrize("field, value", [("max_standing", 0.0), ("standing_speed", -1.0)])
def test_bad_standing_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        ObstacleMemory(MOUNT.matrix(), ObstacleMemoryConfig(**{field: value}))
