"""`vineyard-nav bringup` as a user runs it: the six node processes come up on the graph, and
Ctrl-C or SIGTERM stops the bring-up and every node it started, also when it was started as a
script's background job (SIGINT ignored)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rclpy.node import Node

from conftest import as_a_background_job
from vineyard_nav.tools.bringup import NAVIGATION_NODES
from vineyard_nav.tools.stop_signals import stop_on_interrupt_and_terminate


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(child) for child in path.read_text().split()] if path.exists() else []


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in status  # a zombie has exited; its parent has not reaped it


@pytest.mark.parametrize(("stop", "background"), [
    (signal.SIGINT, True), (signal.SIGTERM, False)], ids=["ctrl_c_background_job", "sigterm"])
def test_bringup_starts_every_node_and_stops_them_all(stop, background, ros_context):
    command = [sys.executable, "-m", "vineyard_nav.cli", "bringup", "--robot", "jackal"]
    bringup = subprocess.Popen(as_a_background_job(command) if background else command,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=os.environ.copy())
    observer = Node("bringup_observer", context=ros_context)
    nodes: list[int] = []
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and not set(NAVIGATION_NODES) <= set(
                observer.get_node_names()):
            assert bringup.poll() is None, bringup.communicate()[1]
            time.sleep(0.2)
        assert set(NAVIGATION_NODES) <= set(observer.get_node_names())
        nodes = _children(bringup.pid)
        assert len(nodes) == len(NAVIGATION_NODES)
        bringup.send_signal(stop)
        _, stderr = bringup.communicate(timeout=30)
        assert bringup.returncode == 0, stderr
        assert "[bringup] stopping" in stderr
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(map(_alive, nodes)):
            time.sleep(0.1)
        assert not [pid for pid in nodes if _alive(pid)]
    finally:
        observer.destroy_node()
        for pid in [bringup.pid, *nodes]:
            with contextlib.suppress(ProcessLookupError):
                if _alive(pid):
                    os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            bringup.communicate(timeout=5)


def test_sigterm_raises_keyboard_interrupt_inside_and_the_old_handlers_come_back_after():
    before = {number: signal.getsignal(number) for number in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        with pytest.raises(KeyboardInterrupt, match="SIGTERM"), \
                stop_on_interrupt_and_terminate():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5.0)  # the handler raises at the next bytecode, long before this ends
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    finally:
        fallback = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}
        for number, handler in before.items():  # None: a C handler (rclpy's), not restorable
            signal.signal(number, fallback[number] if handler is None else handler)


def test_sigterm_to_the_demo_stops_the_node_processes_it_started(ros_domain, tmp_path):
    """SIGTERM's default action would end the demo and orphan its six node processes."""
    demo = subprocess.Popen(
        [sys.executable, "-m", "vineyard_nav.cli", "demo", "--output", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ.copy())
    # The slowest node to come up logs once its solver is built; the supervisor starts last.
    logs = [tmp_path / "logs" / f"{name}.log" for name in ("nmpc_controller", "supervisor")]
    nodes: list[int] = []
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and not all(
                log.exists() and log.stat().st_size for log in logs):
            assert demo.poll() is None, demo.communicate()[1]
            time.sleep(0.2)
        nodes = _children(demo.pid)
        assert len(nodes) == len(NAVIGATION_NODES)
        demo.send_signal(signal.SIGTERM)
        _, stderr = demo.communicate(timeout=30)
        assert demo.returncode == 130, stderr
        assert "vineyard-nav demo: stopped" in stderr
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(map(_alive, nodes)):
            time.sleep(0.1)
        assert not [pid for pid in nodes if _alive(pid)]
    finally:
        for pid in [demo.pid, *nodes]:
            with contextlib.suppress(ProcessLookupError):
                if _alive(pid):
                    os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            demo.communicate(timeout=5)
