"""The simulator's physics and camera threads: steady ticks, errors survived, a clean stop."""

from __future__ import annotations

import threading
import time

from vineyard_nav.sim.periodic import PeriodicThread


def wait_for(condition, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return False


def test_ticks_until_stopped_and_not_after():
    ticks = []
    thread = PeriodicThread("test", lambda: 100.0, lambda: ticks.append(time.monotonic()),
                            on_error=lambda error: None)
    thread.start()
    assert wait_for(lambda: len(ticks) >= 5)
    thread.stop()
    assert not thread.running
    count = len(ticks)
    time.sleep(0.1)
    assert len(ticks) == count


def test_an_exception_is_reported_and_the_ticks_go_on():
    errors, ticks = [], []

    def tick() -> None:
        ticks.append(1)
        if len(ticks) == 2:
            raise RuntimeError("bad step")

    thread = PeriodicThread("test", lambda: 100.0, tick, on_error=errors.append)
    thread.start()
    assert wait_for(lambda: len(ticks) >= 4)
    thread.stop()
    assert len(errors) == 1 and str(errors[0]) == "bad step"


def test_the_rate_is_read_every_tick():
    """A changed camera_rate parameter applies without a restart."""
    rate = {"value": 1000.0}
    ticks = []
    thread = PeriodicThread("test", lambda: rate["value"], lambda: ticks.append(1),
                            on_error=lambda error: None)
    thread.start()
    assert wait_for(lambda: len(ticks) >= 3)
    rate["value"] = 0.1  # one tick per 10 s from here
    time.sleep(0.05)
    count = len(ticks)
    time.sleep(0.3)
    assert len(ticks) <= count + 1
    thread.stop()


def test_stop_from_its_own_callback_does_not_deadlock():
    holder: dict[str, PeriodicThread] = {}
    done = threading.Event()

    def tick() -> None:
        holder["thread"].stop()
        done.set()

    holder["thread"] = PeriodicThread("test", lambda: 100.0, tick, on_error=lambda e: None)
    holder["thread"].start()
    assert done.wait(5.0)
    assert wait_for(lambda: not holder["thread"]._thread.is_alive())
