"""supervisor: the behaviour tree, and the one voice that reaches the robot's cmd_vel.

Controllers publish geometry_msgs/TwistStamped on their own topics, stamped with the camera
frame they were computed from; the supervisor forwards the active one the moment it
arrives, clamped to the robot limits and through the collision guard (which reads the raw
sensor on its own subscription, so a crash or a bad fit elsewhere cannot switch it off), as
Twist or TwistStamped, and otherwise publishes at publish_rate so twist_mux's 0.5 s timeout
never fires while a mission runs. When no mission runs (idle, done, stopped, e-stopped) it
sends a few zeros and then falls silent, so other cmd_vel publishers and twist_mux inputs
take over.

The NMPC's own state arrives on nmpc/status (std_msgs/String, core.nmpc_status): a lane its
tracker lost after real travel in the row is the row end (the coast along the tracked row
takes over, through the guard), and no passage (an obstacle across the lane, a state this
package's NMPC does not send) holds the rover at zero; a state older than input_timeout is
unknown and changes nothing.

A multi-row mission (rows_to_traverse > 1) turns in the headland at each row end instead of
ending there: the supervisor generates the turn's pivots and straight drives itself (source
headland, like the coast out of the row) and sends them through the same clamp and guard;
supervisor/progress (std_msgs/String, JSON) carries the row index, the rows done, the turn's
phase and side, and why a mission stopped short (the next lane not found after the bounded
search, or a turn the collision guard held for headland_blocked_timeout). A start after a
stop or an e-stop resumes an unfinished mission in its row or turn.

Two latencies for each forwarded command, up to its hand-off to DDS: from the camera frame's
capture stamp (what the rover lives with: the sensor's own processing, transport and us), and
from the frame's publication by its driver (row/frame_arrival, from the DDS source timestamp:
transport, deserialisation and our nodes, the pipeline this package is responsible for).
"""

from __future__ import annotations

import json
import math
import threading
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PolygonStamped, Twist, TwistStamped
from rcl_interfaces.srv import SetParameters
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.parameter import Parameter
from sensor_msgs.msg import TimeReference
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.core.guard_frame_rate import GuardFrameRate, at_ease
from vineyard_nav.core.nmpc_status import parse_nmpc_state
from vineyard_nav.parameters import (
    CAMERA,
    MOTION,
    ROBOT,
    ROW_CONSISTENCY,
    ROW_END_HOLD,
    consistency_limits,
    dataclass_specs,
    odometer,
)
from vineyard_nav.ros.diagnostics import ForwardLatencies, diagnostic_array
from vineyard_nav.ros.extrinsics import SensorExtrinsics
from vineyard_nav.ros.messages import (
    make_header,
    make_twist,
    make_twist_stamped,
    polygon_extent,
    polygon_to_lane,
)
from vineyard_nav.ros.node_tools import (
    QOS,
    GraphNode,
    SharedOdometer,
    command_qos,
    external_publisher_events,
    external_subscription_events,
    latched_qos,
    run_node,
    stamp_nanoseconds,
    stamp_seconds,
    subscribe_odometry,
)
from vineyard_nav.ros.parameters import ParameterSet
from vineyard_nav.ros.sensor_input import SENSOR_INPUT, SensorFrame, SensorInput
from vineyard_nav.supervision.context import Mission, Source, SupervisorContext
from vineyard_nav.supervision.forwarding import CommandForwarder, Forwarded
from vineyard_nav.supervision.parameter_groups import (
    GUARD,
    GUARD_PREFIX,
    MOVING,
    NODE,
    SENSOR,
    VIEW,
    collision_guard,
    command_limits,
    supervisor_config,
    validate_values,
)
from vineyard_nav.supervision.status_report import guard_status, mission_status
from vineyard_nav.supervision.supervisor_config import SupervisorConfig
from vineyard_nav.supervision.tree import Supervisor

SPECS = (*ROBOT, *MOTION, *CAMERA, *QOS, *SENSOR_INPUT, *dataclass_specs(SupervisorConfig),
         *GUARD, *MOVING, *SENSOR, *VIEW, *ROW_CONSISTENCY, *ROW_END_HOLD, *NODE)
CONTROLLER_TOPICS = {Source.NMPC: "nmpc/cmd_vel", Source.FALLBACK: "fallback/cmd_vel",
                     Source.APPROACH: "approach/cmd_vel"}


def sensor_to_base(extrinsics: SensorExtrinsics, frame_id: str) -> np.ndarray | None:
    """The sensor frame's 4x4 transform into base_link: tf2's on a rover that has it, else
    the camera_* mount's; None when tf2 cannot place the frame (it is refused)."""
    return extrinsics.sensor_to_base(frame_id)


class SupervisorNode(GraphNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("supervisor", **node_options)
        self.parameters = ParameterSet(self, SPECS, validate_values)
        self.parameters.on_change(self._on_parameters)
        values = self.parameters.values
        self.state = SupervisorContext(config=supervisor_config(values),
                                         consistency=consistency_limits(values),
                                         mission=Mission(values["mission"]))
        self.supervisor = Supervisor(self.state)
        # Locked: the guard's thread reads it while the forwarder and odometry write it.
        self.odometer = SharedOdometer(odometer(values))
        # Two guards of one configuration: `observer` builds each frame's view on the
        # guard's thread, `guard` limits the commands with the newest one, swapped in under
        # view_lock, so a command is never limited with one view and moved by the motion
        # since another's stamp.
        self.guard = collision_guard(values)
        self.observer = collision_guard(values)
        self.view_lock = threading.Lock()
        self.extrinsics = SensorExtrinsics(self, values)
        self.forwarder = CommandForwarder(command_limits(values), self.guard, self.odometer,
                                          blocked_after=values["blocked_after"],
                                          resume_delay=values["resume_delay"])
        self.last_guard_state: str | None = None
        self.last_view_stamp: float | None = None
        self.zeros_left = 0
        self.blocked_reported = False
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
        self.guard_state_publisher = self.create_publisher(String, "guard/state", latched_qos())
        self.guard_nearest_publisher = self.create_publisher(PointStamped, "guard/nearest", 1)
        self.mission_publisher = self.create_publisher(String, "supervisor/mission",
                                                       latched_qos())
        # Multi-row progress as JSON: row_index, rows_done, phase, turn_side, completion.
        self.progress_publisher = self.create_publisher(String, "supervisor/progress",
                                                        latched_qos())
        self.last_progress: str | None = None
        self.last_motion_time: float | None = None
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "diagnostics", 10)
        for source, topic in CONTROLLER_TOPICS.items():
            self.create_subscription(
                TwistStamped, topic,
                lambda message, source=source: self._on_command(source, message),
                command_qos())
        self.create_subscription(String, "row/status", self._on_row_status, command_qos())
        self.create_subscription(String, "nmpc/status", self._on_nmpc_status, command_qos())
        self.create_subscription(PolygonStamped, "row/borders", self._on_borders, command_qos())
        self.create_subscription(TimeReference, "row/frame_arrival", self._on_frame_arrival,
                                 command_qos())
        self.create_subscription(Bool, "fallback/aligned", self._on_aligned, command_qos())
        self.create_subscription(String, "approach/state", self._on_approach_state,
                                 command_qos())
        # Volatile and reliable: compatible with volatile and transient-local publishers.
        for topic in ("emergency_stop", values["platform_emergency_stop_topic"]):
            if topic:
                self.create_subscription(Bool, topic, self._on_emergency_stop, 10,
                                         event_callbacks=external_subscription_events())
        # The guard reads the raw sensor itself: it must not depend on the row detector. It
        # thins every frame to guard_max_points anyway, so a large one is decoded at the
        # pixel stride that leaves that many (3 at 848x480), not whole; and while nothing is
        # near it observes a camera faster than 15 Hz at 15 Hz (core.guard_frame_rate).
        # Its decode and observe (10-20 ms a frame) have their own callback group: under a
        # multi-threaded executor a command is forwarded while a frame is observed.
        self.guard_frame_rate = GuardFrameRate()
        self.sensor = SensorInput(self, values, self._on_sensor_frame, self._on_sensor_reject,
                                  colour=values[GUARD_PREFIX + "traversable_vegetation"],
                                  callback_group=MutuallyExclusiveCallbackGroup(),
                                  budget=self.guard.config.max_points,
                                  admit=self._admit_sensor_frame)
        subscribe_odometry(self, values["odom_topic"], self.odometer)
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)
        # Relative: the row detector shares the supervisor's robot namespace.
        self.lane_client = self.create_client(
            SetParameters, f"{values['row_detector_node']}/set_parameters")
        self.latencies = ForwardLatencies(size=3000)  # a whole 20 m row at 20 Hz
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
        odometry = values["odom_topic"] or "none (the commands sent)"
        self.get_logger().info(
            f"supervisor up: mission {self.state.mission}, commands on "
            f"{values['cmd_vel_topic']} ({kind}) through the collision guard on "
            f"{self.sensor.topic}, odometry {odometry}, autostart {values['autostart']}")
        # From the camera_* mount; each frame measures the sensor's height above its ground.
        self.get_logger().info(self.guard.describe_height_band())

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

    def _on_nmpc_status(self, message: String) -> None:
        """The NMPC's own state (core.nmpc_status); a value not understood is unknown."""
        state = parse_nmpc_state(message.data)
        if state is None:
            self.get_logger().warning(f"unknown NMPC status '{message.data}': treated as "
                                      "unknown", throttle_duration_sec=5.0)
        self.state.note_nmpc_state(state, self._now())

    def _on_borders(self, message: PolygonStamped) -> None:
        """The row width at the rover (how far to coast out of the row) and the row's angle
        to the rover's heading (a misaligned start goes to the fallback)."""
        try:
            borders = polygon_to_lane(message)
        except ValueError:
            return
        self.state.note_borders(borders, polygon_extent(message))

    def _on_frame_arrival(self, message: TimeReference) -> None:
        """When the driver published the frame with this stamp (row/frame_arrival)."""
        self.latencies.note_publication(stamp_nanoseconds(message.time_ref),
                                        stamp_seconds(message.header.stamp))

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
            self.latencies.note_forwarded(self.get_clock().now().nanoseconds * 1e-9,
                                          stamp_nanoseconds(message.header.stamp),
                                          stamp_seconds(message.header.stamp))

    def _ros_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _admit_sensor_frame(self, header) -> bool:
        nothing_near = at_ease(self.forwarder.last_decision, self.guard.config,
                               self.forwarder.limits.linear_max)
        return self.guard_frame_rate.admit(stamp_seconds(header.stamp), nothing_near)

    def _on_sensor_frame(self, frame: SensorFrame) -> None:
        """The guard's own view of the raw sensor (whatever the row detector makes of it)."""
        values = self.parameters.values
        expected = values["camera_frame"]
        frame_id = frame.header.frame_id
        if expected and frame_id not in (expected, values["base_frame"]):
            self._on_sensor_reject(frame.header, f"frame '{frame_id}' is not camera_frame "
                                                 f"'{expected}'")
            return
        matrix = sensor_to_base(self.extrinsics, frame_id)
        if matrix is None:
            self._on_sensor_reject(frame.header, f"no pose for frame '{frame_id}'")
            return
        stamp = stamp_seconds(frame.header.stamp)
        motion = None
        if self.last_view_stamp is not None and 0.0 <= stamp - self.last_view_stamp < 1.0:
            motion = self.odometer.motion(self.last_view_stamp, stamp)
        self.last_view_stamp = stamp
        try:
            view = self.observer.observe(frame.points, matrix, stamp,
                                         frame.colours, frame.pixels, motion)
            with self.view_lock:
                self.guard.view = view
        except Exception as error:  # a bug costs one frame: the view goes stale, we stop
            self.get_logger().error(f"collision guard failed on a frame "
                                    f"({type(error).__name__}: {error})",
                                    throttle_duration_sec=2.0)

    def _on_sensor_reject(self, header, reason: str) -> None:
        self.get_logger().warning(f"collision guard: frame refused, {reason}",
                                  throttle_duration_sec=2.0)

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
        self.forwarder.restart()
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
        self.extrinsics.configure(values)
        self.state.config = supervisor_config(values)
        self.state.consistency = consistency_limits(values)
        if not self.state.headland.active:  # a turn under way keeps its geometry
            self.state.headland = self.state.config.headland_turn()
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
        progress = json.dumps(self.state.progress())
        if progress != self.last_progress:
            self.last_progress = progress
            self.progress_publisher.publish(String(data=progress))
        return decision, changed

    def _on_timer(self) -> None:
        decision, _ = self._tick()
        if not self.state.mission_running():
            # Silent once the few stop zeros are out, so other publishers take over.
            if self.zeros_left > 0:
                self._send(0.0, 0.0)
            return
        period = 1.0 / self.parameters.values["publish_rate"]
        if self._now() - self.last_sent < 0.9 * period:
            return
        command = self.state.fresh_command(decision.source) if decision.source is not (
            Source.NONE) else None
        if command is None:
            self._send(0.0, 0.0)
        else:
            self._send(command.linear, command.angular)

    def _send(self, linear: float, angular: float) -> None:
        values = self.parameters.values
        running = self.state.mission_running()
        if running:
            self.zeros_left = values["stop_zeros"]
        elif self.zeros_left <= 0:
            return
        else:
            self.zeros_left -= 1
        driving = running and self.state.decision.source is not Source.NONE
        sent_at = self._ros_now()
        with self.view_lock:
            forwarded = self.forwarder.forward(linear, angular, sent_at, driving=driving)
        self.state.note_forwarded((linear, angular), (forwarded.linear, forwarded.angular),
                                  self._now())
        self.state.travelled = self.forwarder.travelled
        if self.last_motion_time is not None and sent_at > self.last_motion_time:
            self.state.note_motion(self.forwarder.odometer.motion(self.last_motion_time,
                                                                  sent_at))
        self.last_motion_time = sent_at
        self._note_guard(forwarded)
        now = self._now()
        self.last_sent, self.last_linear = now, forwarded.linear
        self.forwarded += 1
        header = make_header(values["base_frame"], self.get_clock().now().to_msg())
        stamped = make_twist_stamped(forwarded.linear, forwarded.angular, header)
        if values["cmd_vel_stamped"]:
            self.command_publisher.publish(stamped)
        else:
            self.command_publisher.publish(make_twist(forwarded.linear, forwarded.angular))
        self.applied_publisher.publish(stamped)

    def _note_guard(self, forwarded: Forwarded) -> None:
        """guard/state on every change, and blocked in supervisor/state and the log."""
        guard = forwarded.guard
        if guard.state.value != self.last_guard_state:
            self.last_guard_state = guard.state.value
            self.guard_state_publisher.publish(String(data=guard.state.value))
            if guard.limited:
                self.get_logger().info(f"collision guard {guard.state.value}: {guard.reason}")
        if guard.nearest is not None and self.guard_nearest_publisher.get_subscription_count():
            point = PointStamped()
            point.header = make_header(self.parameters.values["base_frame"],
                                       self.get_clock().now().to_msg())
            point.point.x, point.point.y = guard.nearest
            self.guard_nearest_publisher.publish(point)
        if forwarded.blocked != self.blocked_reported:
            self.blocked_reported = forwarded.blocked
            if forwarded.blocked:
                self.get_logger().warning(f"blocked: {guard.reason or 'obstacle ahead'}; "
                                          "waiting for the way to clear")
                self.state_publisher.publish(String(data="blocked"))
            else:
                self.get_logger().info("the way is clear again")
                self.state_publisher.publish(String(data=self.state.decision.behaviour))

    def _publish_diagnostics(self) -> None:
        median, p95 = self.latencies.capture.summary()
        pipeline_median, pipeline_p95 = self.latencies.pipeline.summary()
        decision = self.state.decision
        level = "ok" if decision.source is not Source.NONE else "warn"
        now = self._ros_now()
        self.diagnostics_publisher.publish(diagnostic_array(
            self.get_clock().now().to_msg(), "vineyard_nav: supervisor", "robot", level,
            f"{decision.behaviour}: {decision.reason}", {
                **mission_status(self.state, self.forwarded),
                "latency_median_ms": median, "latency_p95_ms": p95,
                "pipeline_latency_median_ms": pipeline_median,
                "pipeline_latency_p95_ms": pipeline_p95,
                **guard_status(self.forwarder.last_decision, self.guard.view,
                               self.forwarder.blocked, self.odometer.odometry_fresh(now),
                               self.odometer.rejected, self.guard_frame_rate.skipped, now),
            }))


def main(args: list[str] | None = None) -> None:
    # One thread: rclpy's two-thread executor measured slower end to end (bench graph, depth
    # 848x480 30 Hz: 27 fps, p95 148 ms against 30 fps, 70 ms) than the queueing it saves;
    # the guard's own callback group and the locks let threads=2 be tried again.
    run_node(SupervisorNode, args, threads=1)


if __name__ == "__main__":
    main()
