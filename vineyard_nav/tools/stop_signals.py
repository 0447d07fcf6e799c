"""Ctrl-C and SIGTERM stop our long-running commands, whatever the shell that started them did.

A non-interactive shell starts a background job (`cmd &` in a script, CI runners, some
supervisors) with SIGINT ignored, and Python then keeps it ignored instead of raising
KeyboardInterrupt; every process started from there inherits the same. A bag player or a
bring-up started that way would ignore the SIGINT that rclpy nodes, `ros2 bag play` and our
own bring-up use to stop things cleanly, and would have to be killed. rclpy installs its own
handlers over an ignored SIGINT for the same reason. The `vineyard-nav` command does the same
around every subcommand, none of which runs under rclpy's handlers; SIGTERM then also runs
the finally blocks that stop the node processes a bring-up or a closed-loop run started,
where its default action would leave them running.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


def _interrupt(signum: int, frame) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


@contextlib.contextmanager
def stop_on_interrupt_and_terminate() -> Iterator[None]:
    """Inside: SIGINT and SIGTERM raise KeyboardInterrupt; outside: the handlers as before.

    Only the main thread may set handlers; elsewhere (a command run from a test thread) this
    leaves the handlers alone.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {number: signal.signal(number, _interrupt)
                for number in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for number, handler in previous.items():
            if handler is not None:  # None: a handler from C (rclpy's), not ours to restore
                signal.signal(number, handler)
