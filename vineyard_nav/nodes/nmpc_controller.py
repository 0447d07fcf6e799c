"""nmpc_controller: lane borders and obstacle points in, the NMPC's command out.

Subscribes row/lane, row/borders, row/obstacles (joined by stamp) and supervisor/command
(what was really applied, for the input-rate term); publishes nmpc/cmd_vel
(TwistStamped, stamped with the camera frame it answers), nmpc/status (std_msgs/String, one
of core.nmpc_status's states, with every answer: the supervisor turns a lost lane into the
row end), nmpc/path (nav_msgs/Path of the predicted trajectory) and
diagnostics with solve-time statistics. No row, an unusable
row frame or a row estimate older than lane_timeout gives a zero command. A camera faster
than control_rate has frames skipped, not queued (core.control_pacing).
"""

from __future__ import annotations

import math
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Path
from std_msgs.msg import String

from vineyard_nav.core.control_pacing import ControlPacing
from vineyard_nav.core.lane_tracking import LaneTrackerConfig
from vineyard_nav.core.nmpc_config import NmpcConfig, NmpcResult
from vineyard_nav.core.nmpc_status import NmpcState, result_state
from vineyard_nav.core.row_following import RowFollower, RowFrameInput
from vineyard_nav.parameters import (
    MOTION,
    ROBOT,
    ParameterSpec,
    build_config,
    dataclass_specs,
    velocity_limits,
)
from vineyard_nav.ros.diagnostics import RollingTimes, diagnostic_array
from vineyard_nav.ros.messages import make_header, make_twist_stamped
from vineyard_nav.ros.node_tools import (
    GraphNode,
    applied_command,
    command_qos,
    run_node,
    subscribe_odometry,
)
from vineyard_nav.ros.parameters import ParameterSet
from vineyard_nav.ros.row_inputs import RowFrame, subscribe_row_frames

NODE = (
    ParameterSpec("lane_timeout", 0.5,
                  "A row estimate older than this [s] gives a zero command.", 0.05, 5.0),
    ParameterSpec("control_rate", 20.0,
                  "Most NMPC solves per second [Hz]; a row frame arriving sooner after the "
                  "last solve is skipped, and the next answers the newer frame. The 15 Hz "
                  "camera of the suite is solved frame by frame; 30 Hz is two of three.",
                  1.0, 100.0),
    ParameterSpec("compensate_delay", True,
                  "Move each lane from its camera frame's time to now with the applied "
                  "commands, so the plan starts where the rover is, not where it was."),
)
TRACKER = dataclass_specs(LaneTrackerConfig, prefix="lane_tracking_")
SPECS = (*ROBOT, *MOTION,
         *dataclass_specs(NmpcConfig, skip={"limits", "safety_margin", "warm_up"}),
         *TRACKER, *NODE)


def tracker_config(values: dict[str, Any]) -> LaneTrackerConfig:
    return build_config(LaneTrackerConfig, values, prefix="lane_tracking_")


def _validate(values: dict[str, Any]) -> None:
    nmpc_config(values)
    tracker_config(values)


def nmpc_config(values: dict[str, Any]) -> NmpcConfig:
    return build_config(NmpcConfig, values, overrides={
        "limits": velocity_limits(values), "safety_margin": float(values["safety_margin"])})


class _FollowerOdometry:
    """Odometry into whichever RowFollower the node has now (a parameter change rebuilds it)."""

    def __init__(self, node) -> None:
        self.node = node

    def add_odometry(self, time: float, linear: float, angular: float) -> str | None:
        return self.node.follower.note_odometry(time, linear, angular)


class NmpcControllerNode(GraphNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("nmpc_controller", **node_options)
        self.parameters = ParameterSet(self, SPECS, _validate)
        self.parameters.on_change(self._configure)
        self.command_publisher = self.create_publisher(TwistStamped, "nmpc/cmd_vel",
                                                       command_qos())
        self.path_publisher = self.create_publisher(Path, "nmpc/path", 1)
        # Reliable, newest only, with every answer: the supervisor acts on the current one.
        self.status_publisher = self.create_publisher(String, "nmpc/status", command_qos())
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "diagnostics", 10)
        subscribe_row_frames(self, self._control)
        self.create_subscription(TwistStamped, "supervisor/command", self._on_applied,
                                 command_qos())
        subscribe_odometry(self, self.parameters.values["odom_topic"], _FollowerOdometry(self))
        self.last_frame_time = float("-inf")
        self.stale_reported = False
        self.solve_times = RollingTimes()
        self.frame_delays = RollingTimes()
        self.counts = {"steps": 0, "failures": 0, "fallbacks": 0, "zero_no_row": 0,
                       "frames_skipped": 0}
        self.last_result: NmpcResult | None = None
        self._configure(self.parameters.values)
        self.create_timer(0.1, self._watchdog)
        self.create_timer(1.0, self._publish_diagnostics)
        config = self.controller.config
        self.get_logger().info(
            f"NMPC ready: horizon {config.horizon} x {config.time_step} s, v_max "
            f"{config.limits.linear_max} m/s, omega_max {config.limits.angular_max} rad/s")

    def _configure(self, values: dict[str, Any]) -> None:
        # Built once per configuration (the warm-up solve happens here, not in the loop).
        self.follower = RowFollower(nmpc_config(values), tracker_config(values),
                                    compensate_delay=values["compensate_delay"])
        self.controller = self.follower.controller
        self.pacing = ControlPacing(values["control_rate"])

    def _on_applied(self, message: TwistStamped) -> None:
        applied = applied_command(self, message)
        if applied is not None:
            self.follower.note_applied(*applied)

    def _ros_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _control(self, frame: RowFrame) -> None:
        self.last_frame_time = time.monotonic()
        self.stale_reported = False
        if frame.problem is not None or frame.lane is None:
            if frame.problem is not None:
                self.get_logger().warning(f"unusable row frame: {frame.problem}",
                                          throttle_duration_sec=2.0)
            self.counts["zero_no_row"] += 1
            self.follower.reset(keep_tracks=True)
            self.pacing.reset()
            self._publish_command(0.0, 0.0, frame.stamp)
            self._publish_status(result_state(None))
            return
        now = self._ros_now()
        if not self.pacing.admit(now):
            self.counts["frames_skipped"] += 1
            return
        stamp = frame.stamp[0] + frame.stamp[1] * 1e-9
        result = self.follower.step(
            RowFrameInput(frame.lane, frame.borders, frame.obstacles, stamp, frame.seen_length),
            now)
        self.last_result = result
        self.counts["steps"] += 1
        self.solve_times.add(result.solve_time * 1e3)
        if not result.success:
            self.counts["failures"] += 1
        if result.used_fallback:
            self.counts["fallbacks"] += 1
            self.get_logger().warning(
                f"NMPC {result.status}: using {result.fallback.value}",
                throttle_duration_sec=2.0)
        linear, angular = result.command
        self._publish_command(linear, angular, frame.stamp)
        self._publish_status(result_state(result))
        self.frame_delays.add((self._ros_now() - frame.stamp[0] - frame.stamp[1] * 1e-9) * 1e3)
        if self.path_publisher.get_subscription_count():
            self._publish_path(result, frame.stamp)

    def _publish_command(self, linear: float, angular: float, stamp: tuple[int, int]) -> None:
        header = make_header(self.parameters.values["base_frame"])
        header.stamp.sec, header.stamp.nanosec = stamp
        self.command_publisher.publish(make_twist_stamped(linear, angular, header))

    def _publish_status(self, state: NmpcState) -> None:
        self.status_publisher.publish(String(data=state.value))

    def _publish_path(self, result: NmpcResult, stamp: float) -> None:
        path = Path()
        path.header = make_header(self.parameters.values["base_frame"])
        path.header.stamp = self.get_clock().now().to_msg()
        for x, y, theta in result.trajectory:
            pose = PoseStamped(header=path.header)
            pose.pose.position.x, pose.pose.position.y = float(x), float(y)
            pose.pose.orientation.z = math.sin(theta / 2.0)
            pose.pose.orientation.w = math.cos(theta / 2.0)
            path.poses.append(pose)
        self.path_publisher.publish(path)

    def _watchdog(self) -> None:
        age = time.monotonic() - self.last_frame_time
        if age <= self.parameters.values["lane_timeout"]:
            return
        if not self.stale_reported and math.isfinite(age):
            self.get_logger().warning(f"row estimate stale ({age:.2f} s): zero command")
            self.stale_reported = True
        self.follower.reset()
        self.pacing.reset()
        now = self.get_clock().now().to_msg()
        self._publish_command(0.0, 0.0, (now.sec, now.nanosec))
        self._publish_status(NmpcState.NO_LANE)

    def _publish_diagnostics(self) -> None:
        median, p95 = self.solve_times.summary()
        delay_median, delay_p95 = self.frame_delays.summary()
        result = self.last_result
        healthy = result is not None and result.success
        self.diagnostics_publisher.publish(diagnostic_array(
            self.get_clock().now().to_msg(), "vineyard_nav: nmpc_controller", "nmpc",
            "ok" if healthy else "warn", result.status if result else "waiting for a lane", {
                **self.counts, "solve_median_ms": median, "solve_p95_ms": p95,
                "frame_to_command_median_ms": delay_median,
                "frame_to_command_p95_ms": delay_p95,
                "last_iterations": result.iterations if result else 0,
            }))


def main(args: list[str] | None = None) -> None:
    run_node(NmpcControllerNode, args)


if __name__ == "__main__":
    main()
