"""The collision guard skips frames of a fast camera only while nothing is near."""

from __future__ import annotations

from test_collision_guard import JACKAL, frame_at, guard_for, simulation

from vineyard_nav.core.guard_frame_rate import GuardFrameRate, at_ease


def _decision(box_along: float | None, speed: float = 1.0):
    """The guard's decision for full speed straight ahead, the rover at 2 m in the row."""
    sim = simulation(box_along)
    guard = guard_for(sim)
    points, colours, matrix = frame_at(sim, 2.0)
    guard.observe(points, matrix, 0.0, colours, len(points))
    return guard.limit(speed, 0.0, 0.01)


def test_an_open_lane_is_at_ease_and_a_box_inside_the_zones_at_full_speed_is_not():
    assert at_ease(_decision(None), JACKAL, 1.0)
    # 2 m ahead: past the stop zone at 1.0 m/s (0.88 m), inside the slow-down zone
    # (2.0 m from the bumper) of the rover's top speed, though clear at a crawl.
    assert not at_ease(_decision(4.0), JACKAL, 1.0)
    crawl = _decision(4.0, speed=0.1)
    assert not at_ease(crawl, JACKAL, 1.0)  # what counts is the top speed, not the command
    assert not at_ease(None, JACKAL, 1.0)


def test_a_30_hz_camera_is_observed_at_15_hz_only_while_nothing_is_near():
    stamps = [i / 30.0 for i in range(12)]
    rate = GuardFrameRate()
    assert [rate.admit(s, nothing_near=True) for s in stamps] == [True, False] * 6
    assert rate.skipped == 6
    near = GuardFrameRate()
    assert all(near.admit(s, nothing_near=False) for s in stamps)


def test_a_15_hz_camera_is_never_thinned_even_with_jitter():
    rate = GuardFrameRate()
    stamps = [0.0, 0.0667, 0.1300, 0.2000, 0.2630]  # +- 3 ms around 15 Hz
    assert all(rate.admit(s, nothing_near=True) for s in stamps)
