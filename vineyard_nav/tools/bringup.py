"""Start the whole node graph as separate processes, the way `ros2 launch` would.

Each node is its own process (`python -m vineyard_nav.nodes.<name> --ros-args ...`), so a
crash in one never takes down the others; a node that dies is restarted only when respawn
is on (the fault evaluation turns it on; a rover's bring-up leaves it off), and Ctrl-C or
SIGTERM stops them all: SIGINT first, SIGTERM, then SIGKILL after a grace period. What to
start comes from vineyard_nav.bringup_plan, the module the launch file reads as well.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from vineyard_nav.bringup_plan import (
    MODULES,
    NAVIGATION_NODES,
    NICENESS,
    PARAMETER_ERROR_EXIT_CODE,
    BringupPlan,
    NodeLaunch,
    node_launches,
)
from vineyard_nav.paths import dds_environment

__all__ = ["MODULES", "NAVIGATION_NODES", "NICENESS", "NodeGraph", "command", "run"]


def command(launch: NodeLaunch) -> list[str]:
    """The node as `python -m vineyard_nav...`, the interpreter this package runs in."""
    return [sys.executable, "-m", launch.module, "--ros-args", *launch.ros_arguments()]


@dataclass
class ManagedNode:
    name: str
    command: list[str]
    respawn: bool
    process: subprocess.Popen | None = None
    restarts: int = 0
    next_start: float = 0.0


@dataclass
class NodeGraph:
    """A set of node processes started, watched and stopped together.

    Either a BringupPlan's nodes (launches) or nodes built from the fields below. Respawn is
    off unless asked for: a controller that crashed must not come back and drive.
    """

    params_files: Sequence[Path] = ()
    namespace: str = ""
    nodes: Sequence[str] = NAVIGATION_NODES
    respawn: bool = False
    log_directory: Path | None = None
    extra_arguments: dict[str, list[str]] = field(default_factory=dict)
    environment: dict[str, str] | None = None
    # Extra niceness per node (only ever lowers its priority, so no privileges are needed).
    niceness: dict[str, int] = field(default_factory=lambda: dict(NICENESS))
    launches: Sequence[NodeLaunch] = ()
    managed: list[ManagedNode] = field(default_factory=list)

    @classmethod
    def from_plan(cls, plan: BringupPlan, **options) -> NodeGraph:
        niceness = {launch.name: launch.niceness for launch in plan.nodes}
        environment = {**os.environ, **plan.environment}
        return cls(nodes=[launch.name for launch in plan.nodes], namespace=plan.namespace,
                   launches=plan.nodes, niceness=niceness, environment=environment, **options)

    def node_launches(self) -> tuple[NodeLaunch, ...]:
        if self.launches:
            return tuple(self.launches)
        return node_launches(self.nodes, self.params_files, self.namespace, self.niceness,
                             self.respawn, self.extra_arguments)

    def start(self) -> None:
        for launch in self.node_launches():
            node = ManagedNode(launch.name, command(launch), launch.respawn)
            self._launch(node)
            self.managed.append(node)

    def _launch(self, node: ManagedNode) -> None:
        output = None
        if self.log_directory is not None:
            self.log_directory.mkdir(parents=True, exist_ok=True)
            mode = "ab" if node.restarts else "wb"  # a fresh log per run, restarts appended
            output = open(self.log_directory / f"{node.name}.log", mode)  # noqa: SIM115
        niceness = self.niceness.get(node.name, 0)
        node.process = subprocess.Popen(
            node.command, stdout=output, stderr=subprocess.STDOUT if output else None,
            env={**dds_environment(self.environment), "PYTHONUNBUFFERED": "1"},
            start_new_session=True,
            preexec_fn=(lambda: os.nice(niceness)) if niceness > 0 else None)
        if output is not None:
            output.close()

    def watch(self) -> list[str]:
        """Restart dead nodes (with back-off); returns the names that died this call."""
        died = []
        now = time.monotonic()
        for node in self.managed:
            if node.process is None or node.process.poll() is None:
                continue
            if node.next_start == 0.0:
                died.append(node.name)
                print(f"[bringup] {node.name} exited with {node.process.returncode}",
                      file=sys.stderr)
                node.next_start = now + min(0.5 * 2**node.restarts, 5.0)
            if (node.respawn and now >= node.next_start
                    and node.process.returncode != PARAMETER_ERROR_EXIT_CODE):
                node.restarts += 1
                node.next_start = 0.0
                print(f"[bringup] restarting {node.name} (restart {node.restarts})",
                      file=sys.stderr)
                self._launch(node)
        return died

    def refused_parameters(self) -> list[str]:
        """Nodes that exited because their parameters are invalid (their log says why)."""
        return [node.name for node in self.managed if node.process is not None
                and node.process.poll() == PARAMETER_ERROR_EXIT_CODE]

    def pid(self, name: str) -> int | None:
        for node in self.managed:
            if node.name == name and node.process is not None:
                return node.process.pid
        return None

    def stop(self, grace: float = 5.0) -> None:
        """SIGINT (rclpy shuts down cleanly), then SIGTERM, then SIGKILL: only our own pids."""
        for node in self.managed:
            node.respawn = False
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 1.0)):
            alive = [n.process for n in self.managed
                     if n.process is not None and n.process.poll() is None]
            if not alive:
                return
            for process in alive:
                with contextlib.suppress(ProcessLookupError):
                    process.send_signal(sig)
            deadline = time.monotonic() + wait
            for process in alive:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(timeout=max(deadline - time.monotonic(), 0.01))


def run(plan: BringupPlan) -> int:
    """Run until Ctrl-C (or SIGTERM: the CLI turns both into KeyboardInterrupt); the exit
    code is 0 on a requested stop, 2 when a node refused its parameters (the whole graph is
    stopped then: the parameters files need fixing, not a half-started rover)."""
    graph = NodeGraph.from_plan(plan)
    names = [launch.name for launch in plan.nodes]
    try:
        graph.start()
        print(f"[bringup] started {', '.join(names)}"
              + (f" in /{plan.namespace}" if plan.namespace else "")
              + ("" if any(launch.respawn for launch in plan.nodes) else " (no respawn)"),
              file=sys.stderr)
        while True:
            graph.watch()
            refused = graph.refused_parameters()
            if refused:
                print(f"[bringup] {', '.join(refused)} refused its parameters; stopping",
                      file=sys.stderr)
                return PARAMETER_ERROR_EXIT_CODE
            time.sleep(0.2)
    except KeyboardInterrupt:
        print("[bringup] stopping", file=sys.stderr)
    finally:
        graph.stop()
    return 0
