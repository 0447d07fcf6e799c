"""Start the whole node graph as separate processes, the way `ros2 launch` would.

Each node is its own process (`python -m vineyard_nav.nodes.<name> --ros-args ...`), so a
crash in one never takes down the others; a node that dies is restarted (respawn), and
Ctrl-C or SIGTERM stops them all: SIGINT first, SIGTERM, then SIGKILL after a grace period.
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

from vineyard_nav.paths import dds_environment

NAVIGATION_NODES = (
    "row_detector", "nmpc_controller", "fallback_controller", "target_detector",
    "target_approach", "supervisor",
)
MODULES = {
    "row_detector": "vineyard_nav.nodes.row_detector",
    "nmpc_controller": "vineyard_nav.nodes.nmpc_controller",
    "fallback_controller": "vineyard_nav.nodes.fallback_controller",
    "target_detector": "vineyard_nav.nodes.target_detector",
    "target_approach": "vineyard_nav.nodes.target_approach",
    "supervisor": "vineyard_nav.nodes.supervisor",
    "baseline_controller": "vineyard_nav.nodes.baseline_controller",
    "simulator": "vineyard_nav.sim.node",
}
# Nodes outside the loop that steers: the detector decodes every 2 MB cloud too, and yields
# to the row detector and the NMPC when they compete for the cores, trading its own latency
# for theirs (`vineyard-nav eval --scenarios target_box`, column cloud-to-cmd p95).
NICENESS = {"target_detector": 5}


def ros_arguments(params_files: Sequence[Path], namespace: str = "",
                  extra: Sequence[str] = ()) -> list[str]:
    arguments = ["--ros-args"]
    for params_file in params_files:
        arguments += ["--params-file", str(params_file)]
    if namespace:
        arguments += ["-r", f"__ns:=/{namespace.strip('/')}"]
    return [*arguments, *extra]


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
    """A set of node processes started, watched and stopped together."""

    params_files: Sequence[Path] = ()
    namespace: str = ""
    nodes: Sequence[str] = NAVIGATION_NODES
    respawn: bool = True
    log_directory: Path | None = None
    extra_arguments: dict[str, list[str]] = field(default_factory=dict)
    environment: dict[str, str] | None = None
    # Extra niceness per node (only ever lowers its priority, so no privileges are needed).
    niceness: dict[str, int] = field(default_factory=lambda: dict(NICENESS))
    managed: list[ManagedNode] = field(default_factory=list)

    def start(self) -> None:
        for name in self.nodes:
            command = [sys.executable, "-m", MODULES[name], *ros_arguments(
                self.params_files, self.namespace, self.extra_arguments.get(name, ()))]
            node = ManagedNode(name, command, self.respawn)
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
            if node.respawn and now >= node.next_start:
                node.restarts += 1
                node.next_start = 0.0
                print(f"[bringup] restarting {node.name} (restart {node.restarts})",
                      file=sys.stderr)
                self._launch(node)
        return died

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


def run(params_files: Sequence[Path], namespace: str = "", nodes: Sequence[str] = (
        NAVIGATION_NODES), respawn: bool = True) -> int:
    """Run until Ctrl-C (or SIGTERM: the CLI turns both into KeyboardInterrupt); the exit
    code is 0 on a requested stop."""
    graph = NodeGraph(params_files=params_files, namespace=namespace, nodes=nodes,
                      respawn=respawn)
    try:
        graph.start()
        print(f"[bringup] started {', '.join(nodes)}"
              + (f" in /{namespace}" if namespace else ""), file=sys.stderr)
        while True:
            graph.watch()
            time.sleep(0.2)
    except KeyboardInterrupt:
        print("[bringup] stopping", file=sys.stderr)
    finally:
        graph.stop()
    return 0
