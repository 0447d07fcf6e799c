"""Shared fixtures: DDS stays on loopback, and every test gets its own ROS domain.

Tests live in one folder per kind, and each test is marked with its folder's name:
  unit/         pure core and tools, no DDS (make test-fast)
  ros/          real nodes over DDS, one at a time or a few together
  closed_loop/  the whole graph or the whole core driving the simulated rover
  packaging/    the package built and installed the colcon way, its installed layout
"""

from __future__ import annotations

import itertools
import os
import re
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("OMP_NUM_THREADS", "1")

REPOSITORY = Path(__file__).resolve().parent.parent
KINDS = ("unit", "ros", "closed_loop", "packaging")

_domains = itertools.count()


def pytest_collection_modifyitems(items) -> None:
    """Mark every test with its kind, the folder it lives in, and the closed-loop tests that
    run the whole core in simulated time (no DDS, deterministic under any load) as lockstep."""
    for item in items:
        kind = Path(str(item.fspath)).parent.name
        if kind in KINDS:
            item.add_marker(getattr(pytest.mark, kind))
        if kind == "closed_loop" and "lockstep" in Path(str(item.fspath)).stem:
            item.add_marker(pytest.mark.lockstep)


def next_domain_id() -> int:
    """A domain no other test of this run uses (0-232 are valid for Fast DDS)."""
    return 100 + (os.getpid() + next(_domains)) % 130


@pytest.fixture
def ros_domain(monkeypatch) -> int:
    domain = next_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain


@pytest.fixture
def ros_context(ros_domain) -> Iterator:
    """A fresh rclpy context on a private domain, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture
def executor(ros_context) -> Iterator:
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=ros_context)
    yield executor
    for node in list(executor.get_nodes()):
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()


def spin_until(executor, predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
    """Spin until the predicate holds; False on timeout (the caller asserts)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
        if predicate():
            return True
    return False


def as_a_background_job(command: list[str]) -> list[str]:
    """The command started the way a script's `command &` starts it: SIGINT ignored (and
    inherited through exec), which Python then leaves ignored instead of raising
    KeyboardInterrupt. Our long-running commands must still stop on Ctrl-C."""
    return [sys.executable, "-c", "import os, signal, sys; signal.signal(signal.SIGINT, "
            "signal.SIG_IGN); os.execv(sys.argv[1], sys.argv[1:])", *command]


def assert_robot_commands_within_limits(commands, fewest: int) -> None:
    """Every cmd_vel a simulated Jackal got (rows of v, omega, time): more than `fewest`,
    finite, and inside config/sim.yaml's limits (0 <= v <= 0.4 m/s, |omega| <= 0.5 rad/s)."""
    import numpy as np

    assert len(commands) > fewest
    assert np.isfinite(commands[:, :2]).all()
    assert (commands[:, 0] >= 0.0).all() and (commands[:, 0] <= 0.4 + 1e-9).all()
    assert (np.abs(commands[:, 1]) <= 0.5 + 1e-9).all()


SUPERVISOR_TRANSITION = re.compile(
    r"\[(\d+\.\d+)\] \[supervisor\]: behaviour: (.+?) \[(\w+)\] - (.*)")


def supervisor_transitions(result) -> list[tuple[float, str, str]]:
    """(wall stamp, behaviour, source) of every transition a closed-loop run's supervisor
    logged, from the log beside the run's plot."""
    assert result.plot is not None
    log = (result.plot.parent / "logs" / "supervisor.log").read_text()
    return [(float(stamp), behaviour, source)
            for stamp, behaviour, source, _ in SUPERVISOR_TRANSITION.findall(log)]
