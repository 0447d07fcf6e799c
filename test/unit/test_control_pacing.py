"""The NMPC's control pacing: a fast camera is solved at the control rate, a slow one frame by
frame, and neither jitter nor a burst changes that."""

import numpy as np
import pytest

from vineyard_nav.core.control_pacing import ControlPacing


def _admitted(pacing: ControlPacing, times) -> list[float]:
    return [time for time in times if pacing.admit(float(time))]


def test_a_30_hz_camera_is_solved_at_the_20_hz_control_rate():
    times = np.arange(300) / 30.0  # 10 s of frames
    solved = _admitted(ControlPacing(20.0), times)
    assert len(solved) == pytest.approx(200, abs=2)
    # Never two solves closer than half a control period, never a gap of two frames.
    gaps = np.diff(solved)
    assert gaps.min() >= 0.5 / 20.0 - 1e-9
    assert gaps.max() <= 2.0 / 30.0 + 1e-9


@pytest.mark.parametrize("camera, control, expected", [(15.0, 20.0, 150), (15.0, 15.0, 150),
                                                       (30.0, 15.0, 150), (30.0, 10.0, 100)])
def test_the_long_run_rate_is_the_lower_of_camera_and_control_under_jitter(camera, control,
                                                                           expected):
    random = np.random.default_rng(4)
    times = np.arange(int(10 * camera)) / camera
    times = times + random.uniform(-0.004, 0.004, times.size)  # the row detector's jitter
    assert len(_admitted(ControlPacing(control), times)) == pytest.approx(expected, rel=0.03)


def test_a_burst_gets_at_most_one_solve_beyond_the_rate_and_the_next_frame_after_it():
    pacing = ControlPacing(20.0)
    burst = 10.0 + np.arange(20) * 0.001  # 20 frames within 20 ms (a node that was blocked)
    assert len(_admitted(pacing, burst)) <= 2
    # A camera frame a control period later is solved: pacing never starves the NMPC.
    assert pacing.admit(10.02 + 1.0 / 20.0)


def test_reset_solves_the_next_frame_and_a_clock_going_back_starts_afresh():
    pacing = ControlPacing(20.0)
    assert pacing.admit(1.0)
    assert not pacing.admit(1.001)
    pacing.reset()  # after a zero command the next frame is not kept waiting
    assert pacing.admit(1.002)
    assert not pacing.admit(1.003)
    assert pacing.admit(0.5)  # a restarted simulation clock
    assert pacing.skipped == 2


@pytest.mark.parametrize("rate", [0.0, -5.0, float("nan"), float("inf")])
def test_a_rate_that_is_not_a_positive_number_is_refused(rate):
    with pytest.raises(ValueError, match="control rate"):
        ControlPacing(rate)
