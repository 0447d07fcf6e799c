"""A listener for closed-loop runs: the latest diagnostics of each node and the mission."""

from __future__ import annotations

import json
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from vineyard_nav.ros.node_tools import GraphNode


class GraphMonitor(GraphNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("graph_monitor", **node_options)
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.behaviours: list[str] = []
        # supervisor/progress as received: (time.monotonic(), the decoded JSON).
        self.progress: list[tuple[float, dict[str, Any]]] = []
        self.create_subscription(DiagnosticArray, "diagnostics", self._on_diagnostics, 20)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(String, "supervisor/state", self._on_state, latched)
        self.create_subscription(String, "supervisor/progress", self._on_progress, latched)

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            name = status.name.split(":")[-1].strip()
            self.diagnostics[name] = {item.key: item.value for item in status.values}
            self.diagnostics[name]["message"] = status.message

    def _on_state(self, message: String) -> None:
        self.behaviours.append(message.data)

    def _on_progress(self, message: String) -> None:
        try:
            self.progress.append((time.monotonic(), json.loads(message.data)))
        except ValueError:
            self.get_logger().error(f"supervisor/progress is not JSON: {message.data[:80]!r}")

    @property
    def mission_complete(self) -> bool:
        return bool(self.behaviours) and self.behaviours[-1] == "mission complete"
