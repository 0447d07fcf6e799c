"""A callback at a steady rate on a thread of its own: the simulator's physics and camera.

As rclpy timers under a MultiThreadedExecutor, the 50 Hz physics step cost a fifth of a core,
almost all of it executor work around a 0.5 ms callback (a wait set rebuilt per tick, a
thread-pool hand-off). On a 2-core machine that is CPU taken from the very nodes under test.
A thread that sleeps until its next tick costs nothing in between, and the executor is left
with what it is for: commands and parameter changes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class PeriodicThread:
    """Calls callback every 1 / rate() seconds (rate is read each tick, so a parameter change
    applies at once) until stopped. A tick that overruns is not made up for with a burst;
    the schedule restarts from now. An exception goes to on_error and the ticks go on."""

    def __init__(self, name: str, rate: Callable[[], float], callback: Callable[[], None],
                 on_error: Callable[[Exception], None]) -> None:
        self._rate, self._callback, self._on_error = rate, callback, on_error
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stopping.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    @property
    def native_id(self) -> int | None:
        """The kernel's thread id once started (for scheduling policy), else None."""
        return self._thread.native_id

    @property
    def running(self) -> bool:
        return self._thread.is_alive() and not self._stopping.is_set()

    def _run(self) -> None:
        next_tick = time.monotonic()
        while not self._stopping.is_set():
            period = 1.0 / self._rate()
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay > 0.0:
                if self._stopping.wait(delay):
                    return
            elif delay < -period:
                next_tick = time.monotonic()
            try:
                self._callback()
            except Exception as error:  # one bad tick must not end the world
                self._on_error(error)
