"""The fault table: stop columns only where a stop is expected."""

from vineyard_nav.tools.evaluation.faults import format_faults


def row(expects_stop: bool) -> dict:
    return {"fault": "f", "expected": "e", "stop_command_s": 7.11, "standstill_s": 49.6,
            "collision": False, "resumed": False, "outcome": "goal_reached", "pass": True,
            "expects_stop": expects_stop}


def test_a_keep_course_fault_shows_no_stop_times():
    line = format_faults([row(False)]).splitlines()[-1]
    assert "7.11" not in line and "49.60" not in line
    assert line.count("n/a") == 3


def test_a_stop_fault_shows_its_stop_times():
    line = format_faults([row(True)]).splitlines()[-1]
    assert "| 7.11 | 49.60 |" in line
