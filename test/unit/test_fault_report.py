"""The fault table: stop columns only where a stop is expected."""

from vineyard_nav.tools.evaluation.faults import format_faults


def row(expects_stop: bool) -> dict:
    return {"fault": "f", "expected": "e", "stop_command_s": 7.11, "standstill_s": 49.6,
            "collision": False, "resumed": False, "outcome": "goal_reached", "pass": True,
            "expects_stop": expects_stop}


def test_a_keep_course_fault_shows_no_stop_times():
    line = format_faults([row(False)]).splitlines()[-1]
    assert "7.11" not in line and "49.60" not in line
    assert line.count("n/a") == 4  # zero cmd, standstill, driven blind, resumed


def test_a_stop_fault_shows_its_stop_times():
    line = format_faults([row(True)]).splitlines()[-1]
    assert "| 7.11 | 49.60 |" in line


def test_a_stop_fault_shows_how_far_the_rover_drove_blind_and_how_close_it_came():
    blind = {**row(True), "blind_distance_m": 0.31, "min_clearance_m": 0.12}
    line = format_faults([blind]).splitlines()[-1]
    assert "| 0.31 | 0.12 |" in line


def test_a_blind_fault_fails_when_the_rover_drives_too_far_without_seeing():
    import numpy as np

    from vineyard_nav.sim.rover import LOG_DTYPE
    from vineyard_nav.tools.evaluation.faults import FAULT_CASES, judge

    case = next(c for c in FAULT_CASES if c.name == "all-invalid cloud")
    times = np.arange(0.0, 20.0, 0.02)
    speed = np.where((times > 6.0) & (times < 8.5), 0.0, 0.4)  # stops 2.5 s late...
    speed[(times > 6.0) & (times < 8.0)] = 0.4
    samples = np.zeros(len(times), dtype=LOG_DTYPE)
    samples["time"], samples["v"] = times, speed
    samples["x"] = np.cumsum(speed) * 0.02
    commands = np.column_stack([speed, np.zeros_like(speed), times])
    events = [(0.0, "rover moving"), (6.0, "fault {...}")]
    late = judge(case, samples, commands, events, "goal_reached")
    assert late["blind_distance_m"] > 0.5 and not late["pass"]
    prompt = speed.copy()
    prompt[(times > 6.3) & (times < 8.5)] = 0.0
    samples["v"], samples["x"] = prompt, np.cumsum(prompt) * 0.02
    commands = np.column_stack([prompt, np.zeros_like(prompt), times])
    quick = judge(case, samples, commands, events, "goal_reached")
    assert quick["blind_distance_m"] < 0.5 and quick["pass"]
