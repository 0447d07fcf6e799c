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
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from rclpy.node import Node

from conftest import REPOSITORY, as_a_background_job
from vineyard_nav.bringup_plan import BringupArguments, plan
from vineyard_nav.nodes.supervisor import SupervisorNode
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


@contextlib.contextmanager
def _launched(command: list[str]) -> Iterator[tuple[subprocess.Popen, list[int]]]:
    """The process and a list for the node pids it starts; on the way out anything of
    them still running is killed, so a failing test leaves no node behind."""
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=os.environ.copy())
    nodes: list[int] = []
    try:
        yield process, nodes
    finally:
        for pid in [process.pid, *nodes]:
            with contextlib.suppress(ProcessLookupError):
                if _alive(pid):
                    os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.communicate(timeout=5)


def _wait_until_up(process: subprocess.Popen, ready: Callable[[], bool]) -> None:
    deadline = time.monotonic() + 90.0
    while time.monotonic() < deadline and not ready():
        assert process.poll() is None, process.communicate()[1]
        time.sleep(0.2)
    assert ready()


def _stop(process: subprocess.Popen, stop: int, nodes: list[int], returncode: int) -> str:
    """Signal the parent: it exits with returncode, and every node it started goes too."""
    process.send_signal(stop)
    _, stderr = process.communicate(timeout=30)
    assert process.returncode == returncode, stderr
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and any(map(_alive, nodes)):
        time.sleep(0.1)
    assert not [pid for pid in nodes if _alive(pid)], stderr
    return stderr


@pytest.mark.parametrize(("stop", "background"), [
    (signal.SIGINT, True), (signal.SIGTERM, False)], ids=["ctrl_c_background_job", "sigterm"])
def test_bringup_starts_every_node_and_stops_them_all(stop, background, ros_context):
    command = [sys.executable, "-m", "vineyard_nav.cli", "bringup", "--robot", "jackal"]
    observer = Node("bringup_observer", context=ros_context)
    try:
        with _launched(as_a_background_job(command) if background else command) as (
                bringup, nodes):
            _wait_until_up(bringup, lambda: set(NAVIGATION_NODES) <= set(
                observer.get_node_names()))
            nodes += _children(bringup.pid)
            assert len(nodes) == len(NAVIGATION_NODES)
            assert "[bringup] stopping" in _stop(bringup, stop, nodes, returncode=0)
    finally:
        observer.destroy_node()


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
    # The slowest node to come up logs once its solver is built; the supervisor starts last.
    logs = [tmp_path / "logs" / f"{name}.log" for name in ("nmpc_controller", "supervisor")]
    with _launched([sys.executable, "-m", "vineyard_nav.cli", "demo", "--output",
                    str(tmp_path)]) as (demo, nodes):
        _wait_until_up(demo, lambda: all(log.exists() and log.stat().st_size for log in logs))
        nodes += _children(demo.pid)
        assert len(nodes) == len(NAVIGATION_NODES)
        stderr = _stop(demo, signal.SIGTERM, nodes, returncode=130)
        assert "vineyard-nav demo: stopped" in stderr


def test_a_params_file_is_layered_over_the_robot_config(tmp_path, ros_domain):
    """The node gets the robot config's values and, where the extra file sets one, its."""
    import rclpy
    from rclpy.context import Context

    extra = tmp_path / "slower.yaml"
    extra.write_text("/**:\n  ros__parameters:\n    max_linear_speed: 0.3\n")
    (supervisor,) = [node for node in plan(
        BringupArguments(robot="jackal", namespace="/", params_files=(extra,)),
        share=REPOSITORY).nodes if node.name == "supervisor"]
    context = Context()
    rclpy.init(args=["supervisor", "--ros-args", *supervisor.ros_arguments()],
               context=context, domain_id=ros_domain)
    try:
        node = SupervisorNode(context=context)
        values = node.parameters.values
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert values["max_linear_speed"] == 0.3  # the extra file
    assert values["cmd_vel_stamped"] is True  # config/jackal.yaml, still there


def test_a_node_refusing_its_parameters_stops_the_whole_bringup(tmp_path, ros_domain):
    typo = tmp_path / "typo.yaml"
    typo.write_text("/**:\n  ros__parameters:\n    max_linear_sped: 0.3\n")
    command = [sys.executable, "-m", "vineyard_nav.cli", "bringup", "--robot", "jackal",
               "--params-file", str(typo)]
    with _launched(command) as (bringup, nodes):
        deadline = time.monotonic() + 90.0
        while bringup.poll() is None and time.monotonic() < deadline:
            nodes += [pid for pid in _children(bringup.pid) if pid not in nodes]
            time.sleep(0.05)
        _, stderr = bringup.communicate(timeout=10)
        assert bringup.returncode == 2, stderr
        assert nodes and not [pid for pid in nodes if _alive(pid)]  # none left running
    assert "did you mean 'max_linear_speed'?" in stderr
    assert "refused its parameters; stopping" in stderr
