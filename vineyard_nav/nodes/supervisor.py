"""supervisor: the behaviour tree, and the one voice that reaches the robot's cmd_vel.

Controllers publish geometry_msgs/TwistStamped on their own topics, stamped with the camera
frame they were computed from; the supervisor forwards the active one (clamped to the robot
limits, as Twist or TwistStamped) the moment it arrives, and otherwise publishes at
publish_rate so twist_mux's 0.5 s timeout never fires while we are in charge.

Two latencies for each forwarded command, up to its hand-off to DDS: from the camera frame's
capture stamp (what the rover lives with: the sensor's own processing, transport and us), and
from the frame's publication by its driver (row/frame_arrival, from the DDS source timestamp:
transport, deserialisation and our nodes, the pipeline this package is responsible for).
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, Twist, TwistStamped
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import TimeReference
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.parameters import ROBOT, ParameterSpec, build_config, dataclass_specs
from vineyard_nav.ros.diagnostics import RollingTimes, diagnostic_array
from vineyard_nav.ros.messages import (
    make_header,
    make_twist,
    make_twist_stamped,
    polygon_extent,
    polygon_to_lane,
)
from vineyard_nav.ros.node_tools import (
    GraphNode,
    command_qos,
    external_publisher_events,
    external_subscription_events,
    latched_qos,
    run_node,
    stamp_nanoseconds,
    stamp_seconds,
)
from vineyard_nav.ros.parameters import ParameterSet
from vineyard_nav.supervision.context import Mission, Source, SupervisorConfig, SupervisorContext
from vineyard_nav.supervision.tree import Supervisor

NODE = (
    ParameterSpec("autostart", False, "Start traversing as soon as the node is up."),
    ParameterSpec("mission", "traverse", "Traverse the row, or traverse and approach targets.",
                  choices=tuple(m.value for m in Mission)),
    ParameterSpec("cmd_vel_topic", "cmd_vel", "The robot's velocity command topic."),
    ParameterSpec("cmd_vel_stamped", False,
                  "Publish TwistStamped (Clearpath Jazzy) instead of Twist (simulators)."),
    ParameterSpec("publish_rate", 20.0, "Minimum command rate [Hz] (twist_mux wants >= 10).",
                  10.0, 100.0),
    ParameterSpec("row_detector_node", "row_detector",
                  "Node whose lane_mode follows this node's lane_mode; relative names resolve "
                  "in this node's namespace (the robot's, e.g. /j100_0000)."),
)
SPECS = (*ROBOT, *dataclass_specs(SupervisorConfig), *NODE)
CONTROLLER_TOPICS = {Source.NMPC: "nmpc/cmd_vel", Source.FALLBACK: "fallback/cmd_vel",
                     Source.APPROACH: "approach/cmd_vel"}


def supervisor_config(values: dict[str, Any]) -> SupervisorConfig:
    return build_config(SupervisorConfig, values)


def clamp_command(linear: float, angular: float, values: dict[str, Any]) -> tuple[float, float]:
    """Never NaN, never beyond the configured limits."""
    if not (math.isfinite(linear) and math.isfinite(angular)):
        return 0.0, 0.0
    linear = min(max(linear, values["min_linear_speed"]), values["max_linear_speed"])
    limit = values["max_angular_speed"]
    return linear, min(max(angular, -limit), limit)


class SupervisorNode(GraphNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("supervisor", **node_options)
        self.parameters = ParameterSet(self, SPECS, supervisor_config)
        self.parameters.on_change(self._on_parameters)
        values = self.parameters.values
        self.state = SupervisorContext(config=supervisor_config(values),
                                         mission=Mission(values["mission"]))
        self.supervisor = Supervisor(self.state)
        self.lane_mode = values["lane_mode"]
        self.started_at = time.monotonic()
        if values["cmd_vel_stamped"]:
            self.command_publisher = self.create_publisher(
                TwistStamped, values["cmd_vel_topic"], 10,
                event_callbacks=external_publisher_events())
        else:
            self.command_publisher = self.create_publisher(
                Twist, values["cmd_vel_topic"], 10, event_callbacks=external_publisher_events())
        # The exact command sent, stamped: controllers and dead reckoning use what was applied.
        self.applied_publisher = self.create_publisher(TwistStamped, "supervisor/command",
                                                       command_qos())
        self.state_publisher = self.create_publisher(String, "supervisor/state", latched_qos())
        self.mission_publisher = self.create_publisher(String, "supervisor/mission",
                                                       latched_qos())
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "diagnostics", 10)
        for source, topic in CONTROLLER_TOPICS.items():
            self.create_subscription(
                TwistStamped, topic,
                lambda message, source=source: self._on_command(source, message),
                command_qos())
        self.create_subscription(String, "row/status", self._on_row_status, command_qos())
        self.create_subscription(PolygonStamped, "row/borders", self._on_borders, command_qos())
        self.create_subscription(TimeReference, "row/frame_arrival", self._on_frame_arrival,
                                 command_qos())
        self.create_subscription(Bool, "fallback/aligned", self._on_aligned, command_qos())
        self.create_subscription(String, "approach/state", self._on_approach_state,
                                 command_qos())
        # Volatile and reliable: compatible with volatile and transient-local publishers.
        self.create_subscription(Bool, "emergency_stop", self._on_emergency_stop, 10,
                                 event_callbacks=external_subscription_events())
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)
        # Relative: the row detector shares the supervisor's robot namespace.
        self.lane_client = self.create_client(
            SetParameters, f"{values['row_detector_node']}/set_parameters")
        self.latency = RollingTimes(size=3000)  # a whole 20 m row at 20 Hz
        self.pipeline_latency = RollingTimes(size=3000)
        self.publications: OrderedDict[int, float] = OrderedDict()  # frame stamp [ns] -> [s]
        self.last_sent = float("-inf")
        self.last_linear = 0.0
        self.forwarded = 0
        self.create_timer(1.0 / values["publish_rate"], self._on_timer)
        self.create_timer(1.0, self._publish_diagnostics)
        if values["autostart"]:
            self.state.start()
        self.mission_publisher.publish(String(data=self.state.mission.value))
        self._tick()
        kind = "TwistStamped" if values["cmd_vel_stamped"] else "Twist"
        self.get_logger().info(
            f"supervisor up: mission {self.state.mission}, commands on "
            f"{values['cmd_vel_topic']} ({kind}), autostart {values['autostart']}")

    def _now(self) -> float:
        return time.monotonic() - self.started_at

    # Inputs -------------------------------------------------------------------------------
    def _on_row_status(self, message: String) -> None:
        try:
            status = RowStatus(message.data)
        except ValueError:
            self.get_logger().warning(f"unknown row status '{message.data}'",
                                      throttle_duration_sec=5.0)
            status = RowStatus.INVALID_INPUT
        self.state.note_row_status(status, self._now())

    def _on_borders(self, message: PolygonStamped) -> None:
        """The row width at the rover (how far to coast out of the row) and the row's angle
        to the rover's heading (a misaligned start goes to the fallback)."""
        try:
            borders = polygon_to_lane(message)
        except ValueError:
            return
        if borders is not None and self.state.row_status is RowStatus.OK:
            self.state.note_row_width(borders)
        extent = polygon_extent(message)
        evidence = extent[1] - extent[0] if extent is not None else 0.0
        self.state.note_row_heading(borders.middle.angle if borders is not None else None,
                                    evidence)

    def _on_frame_arrival(self, message: TimeReference) -> None:
        """When the driver published the frame with this stamp (row/frame_arrival)."""
        self.publications[stamp_nanoseconds(message.time_ref)] = stamp_seconds(
            message.header.stamp)
        while len(self.publications) > 64:  # a few seconds of frames
            self.publications.popitem(last=False)

    def _on_command(self, source: Source, message: TwistStamped) -> None:
        linear, angular = message.twist.linear.x, message.twist.angular.z
        if not (math.isfinite(linear) and math.isfinite(angular)):
            self.get_logger().warning(f"{source} sent a non-finite command; ignored",
                                      throttle_duration_sec=2.0)
            return
        self.state.note_command(source, linear, angular, self._now())
        if source is not Source.NMPC and source is not self.state.decision.source:
            return  # a standby controller's heartbeat: the timer's tick hands over to it
        decision, _ = self._tick()
        if decision.source is source:
            self._send(linear, angular)
            now = self.get_clock().now().nanoseconds * 1e-9
            age = now - stamp_seconds(message.header.stamp)
            if 0.0 <= age < 10.0:
                self.latency.add(age * 1e3)
            published = self.publications.get(stamp_nanoseconds(message.header.stamp))
            if published is not None and 0.0 <= now - published < 10.0:
                self.pipeline_latency.add((now - published) * 1e3)

    def _on_aligned(self, message: Bool) -> None:
        self.state.fallback_aligned = bool(message.data)

    def _on_approach_state(self, message: String) -> None:
        self.state.approach_state = message.data
        self.state.approach_state_time = self._now()

    def _on_emergency_stop(self, message: Bool) -> None:
        if message.data and not self.state.emergency_stop:
            self.state.emergency_stop = True
            self._tick()
            self._send(0.0, 0.0)

    def _on_start(self, request, response):
        self.state.start()
        response.success, response.message = True, "started"
        self._tick()
        return response

    def _on_stop(self, request, response):
        self.state.stop()
        self._tick()
        self._send(0.0, 0.0)
        response.success, response.message = True, "stopped"
        return response

    def _on_parameters(self, values: dict[str, Any]) -> None:
        lane_changed = values["lane_mode"] != self.lane_mode
        self.lane_mode = values["lane_mode"]
        self.state.config = supervisor_config(values)
        self.state.mission = Mission(values["mission"])
        self.mission_publisher.publish(String(data=self.state.mission.value))
        if lane_changed:
            self._propagate_lane(values["lane_mode"])

    def _propagate_lane(self, lane_mode: str) -> None:
        if not self.lane_client.service_is_ready():
            self.get_logger().warning("row detector parameter service not available; lane "
                                      "mode not forwarded")
            return
        request = SetParameters.Request(
            parameters=[Parameter("lane_mode", value=lane_mode).to_parameter_msg()])
        self.lane_client.call_async(request)

    # Output -------------------------------------------------------------------------------
    def _tick(self):
        decision, changed = self.supervisor.tick(self._now())
        if changed:
            self.get_logger().info(
                f"behaviour: {decision.behaviour} [{decision.source}] - {decision.reason}")
            self.state_publisher.publish(String(data=decision.behaviour))
        return decision, changed

    def _on_timer(self) -> None:
        decision, _ = self._tick()
        period = 1.0 / self.parameters.values["publish_rate"]
        if self._now() - self.last_sent < 0.9 * period:
            return
        if decision.source is Source.COAST:
            self._send(self.state.config.exit_speed, 0.0)
            return
        command = self.state.fresh_command(decision.source) if decision.source is not (
            Source.NONE) else None
        if command is None:
            self._send(0.0, 0.0)
        else:
            self._send(command.linear, command.angular)

    def _send(self, linear: float, angular: float) -> None:
        values = self.parameters.values
        if self.state.decision.source is Source.NONE:
            linear, angular = 0.0, 0.0
        linear, angular = clamp_command(linear, angular, values)
        now = self._now()
        if self.last_sent > float("-inf"):
            self.state.travelled += max(self.last_linear, 0.0) * min(now - self.last_sent, 0.2)
        self.last_sent, self.last_linear = now, linear
        self.forwarded += 1
        header = make_header(values["base_frame"], self.get_clock().now().to_msg())
        stamped = make_twist_stamped(linear, angular, header)
        if values["cmd_vel_stamped"]:
            self.command_publisher.publish(stamped)
        else:
            self.command_publisher.publish(make_twist(linear, angular))
        self.applied_publisher.publish(stamped)

    def _publish_diagnostics(self) -> None:
        median, p95 = self.latency.summary()
        pipeline_median, pipeline_p95 = self.pipeline_latency.summary()
        decision = self.state.decision
        level = "ok" if decision.source is not Source.NONE else "warn"
        self.diagnostics_publisher.publish(diagnostic_array(
            self.get_clock().now().to_msg(), "vineyard_nav: supervisor", "robot", level,
            f"{decision.behaviour}: {decision.reason}", {
                "behaviour": decision.behaviour, "source": decision.source.value,
                "mission": self.state.mission.value,
                "mission_complete": self.state.mission_complete,
                "travelled_m": self.state.travelled, "commands_sent": self.forwarded,
                "latency_median_ms": median, "latency_p95_ms": p95,
                "pipeline_latency_median_ms": pipeline_median,
                "pipeline_latency_p95_ms": pipeline_p95,
            }))


def main(args: list[str] | None = None) -> None:
    run_node(SupervisorNode, args)


if __name__ == "__main__":
    main()
