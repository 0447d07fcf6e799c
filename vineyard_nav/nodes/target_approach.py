"""target_approach: drive to a stop pose beside a detected target, hold, then hand back.

Subscribes targets/detections (PointCloud2 from target_detector) and targets/point (any
detector's PointStamped), odom_topic (the base's odometry, for dead reckoning once
the target leaves the camera's view; supervisor/command, the applied command, while odometry
is absent or stalled), row/lane, row/borders and row/obstacles (joined by
stamp: the lane aligns the stop heading with the row, the borders and obstacle points place
the stop pose in the row and constrain this node's own NMPC, which drives the approach) and
supervisor/mission. Publishes approach/cmd_vel (TwistStamped), approach/state
(idle, approaching, holding, done) and approach/goal (PointStamped) at 20 Hz.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped, TwistStamped
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String

from vineyard_nav.core.approach import TargetApproach
from vineyard_nav.core.approach_config import (
    ApproachOutput,
    RowCorridor,
    StopPose,
    TargetApproachConfig,
)
from vineyard_nav.core.cloud_codec import structured_view
from vineyard_nav.core.geometry import Lane
from vineyard_nav.core.lane_tracking import lane_in_frame
from vineyard_nav.core.nmpc_controller import NmpcController
from vineyard_nav.core.pose import Pose, point_to_frame, to_frame
from vineyard_nav.core.targets import TargetDetection
from vineyard_nav.parameters import (
    MOTION,
    ROBOT,
    build_config,
    dataclass_specs,
    footprint_specs,
    odometer,
    planner_config,
)
from vineyard_nav.ros.messages import make_header, make_twist_stamped
from vineyard_nav.ros.node_tools import (
    GraphNode,
    applied_command,
    command_qos,
    latched_qos,
    run_node,
    stamp_seconds,
    subscribe_odometry,
)
from vineyard_nav.ros.parameters import ParameterSet
from vineyard_nav.ros.row_inputs import RowFrame, subscribe_row_frames

LIMITS = {"maximum_linear_speed": "max_linear_speed",
          "maximum_angular_speed": "max_angular_speed", "safety_margin": "safety_margin"}
SPECS = (*ROBOT, *MOTION, *dataclass_specs(TargetApproachConfig, skip=set(LIMITS)),
         *footprint_specs())
APPROACH_MISSION = "traverse_and_approach"
# A detector that publishes targets/detections also publishes its best one on targets/point;
# while the detections are live [s], the point is the same target again and is ignored.
POINT_SUPERSEDED_FOR = 1.0
# Camera frames older than this [s] are dropped: the motion history does not reach back.
MAXIMUM_INPUT_AGE = 1.0


def approach_config(values: dict[str, Any]) -> TargetApproachConfig:
    return build_config(TargetApproachConfig, values, overrides={
        field: float(values[name]) for field, name in LIMITS.items()})


def _validate(values: dict[str, Any]) -> None:
    approach_config(values)
    planner_config(values)


def approach_planner(values: dict[str, Any]) -> NmpcController:
    """The row follower's NMPC with the robot's limits, R and footprint (planner_config): its
    own instance, so its warm start is never the row follower's."""
    return NmpcController(planner_config(values))


def detections_from_cloud(message: PointCloud2) -> list[TargetDetection]:
    view = structured_view(message).reshape(-1)
    names = view.dtype.names or ()
    detections = []
    for row in view:
        size = tuple(float(row[n]) if n in names else 0.0 for n in ("size_x", "size_y",
                                                                     "size_z"))
        confidence = float(row["confidence"]) if "confidence" in names else 1.0
        detection = TargetDetection((float(row["x"]), float(row["y"]), float(row["z"])), size,
                                    confidence, 0)
        if detection.is_finite():
            detections.append(detection)
    return detections


class TargetApproachNode(GraphNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("target_approach", **node_options)
        self.parameters = ParameterSet(self, SPECS, _validate)
        self.parameters.on_change(lambda values: self._configure(values))
        self.command_publisher = self.create_publisher(TwistStamped, "approach/cmd_vel",
                                                       command_qos())
        self.state_publisher = self.create_publisher(String, "approach/state", command_qos())
        self.goal_publisher = self.create_publisher(PointStamped, "approach/goal", 1)
        self.create_subscription(PointCloud2, "targets/detections", self._on_detections,
                                 command_qos())
        self.create_subscription(PointStamped, "targets/point", self._on_point, command_qos())
        self.create_subscription(TwistStamped, "supervisor/command", self._on_applied,
                                 command_qos())
        subscribe_row_frames(self, self._on_row_frame)
        self.create_subscription(String, "supervisor/mission", self._on_mission, latched_qos())
        # Inputs wait here with their camera stamps until the timer moves them to its now.
        self.pending: list[tuple[float, TargetDetection]] = []
        self.last_detections_time = -math.inf
        self.applied = (0.0, 0.0)
        self.odometer = odometer(self.parameters.values)
        subscribe_odometry(self, self.parameters.values["odom_topic"], self.odometer)
        self.last_tick: float | None = None
        self.row_frame: RowFrame | None = None
        self.new_row_frame = False
        self.logged_stop_poses: set[tuple[int | None, str]] = set()
        self.mission = ""
        self.last_state = ""
        self.ticks = 0
        self._configure(self.parameters.values)
        self.create_timer(0.05, self._on_timer)

    def _configure(self, values: dict[str, Any]) -> None:
        self.approach = TargetApproach(approach_config(values), approach_planner(values))

    def _on_detections(self, message: PointCloud2) -> None:
        self.last_detections_time = time.monotonic()
        stamp = stamp_seconds(message.header.stamp)
        try:
            self.pending.extend((stamp, d) for d in detections_from_cloud(message))
        except (ValueError, KeyError) as error:
            self.get_logger().warning(f"bad detections cloud: {error}",
                                      throttle_duration_sec=5.0)

    def _on_point(self, message: PointStamped) -> None:
        if time.monotonic() - self.last_detections_time < POINT_SUPERSEDED_FOR:
            return  # the same frame's best detection, without its size: counted once only
        if message.header.frame_id not in ("", self.parameters.values["base_frame"]):
            self.get_logger().warning(f"target point in frame '{message.header.frame_id}', "
                                      "expected base_link", throttle_duration_sec=5.0)
            return
        point = message.point
        detection = TargetDetection((point.x, point.y, point.z), (0.0, 0.0, 0.0), 1.0, 0)
        if detection.is_finite():
            self.pending.append((stamp_seconds(message.header.stamp), detection))

    def _on_applied(self, message: TwistStamped) -> None:
        applied = applied_command(self, message)
        if applied is not None:
            self.applied = applied[1:]
            self.odometer.add_command(*applied)

    def _ros_now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_row_frame(self, frame: RowFrame) -> None:
        usable = frame.problem is None and frame.lane is not None
        self.row_frame = frame if usable else None
        self.new_row_frame = usable

    def _since(self, stamp: float, now: float) -> tuple[float, float, float] | None:
        """The rover's motion from a camera stamp to now, from odometry (or the commands it
        was sent); None for a stamp too old (or from the future) to be moved.

        A frame is 100-300 ms old when it is used here; at 0.4 m/s, taking its target as
        where it is now put the stop pose 0.1-0.2 m beyond the target. The wheels follow a
        command command_delay after it was sent, so motion from the commands is that of the
        ones sent that much earlier.
        """
        if not 0.0 <= now - stamp < MAXIMUM_INPUT_AGE:
            return None
        return self.odometer.motion(stamp, now, self.approach.config.command_delay)

    def _measured_motion(self, now: float) -> Pose | None:
        """The rover's motion since the last tick from odometry, or None when odometry does
        not cover it (the approach then models it from the applied commands).

        Integrating the commands drifts with every guard stop and start the drive's
        acceleration limit shapes: 0.2 m short of the stop pose after a few dozen."""
        previous, self.last_tick = self.last_tick, now
        if previous is None or not 0.0 < now - previous < MAXIMUM_INPUT_AGE:
            return None
        if self.odometer.source(previous, now) != "odometry":
            return None
        return self.odometer.motion(previous, now)

    def _row_now(self, now: float) -> tuple[Lane | None, RowCorridor | None]:
        """The last row frame's lane (every tick) and corridor (once), moved to now."""
        frame = self.row_frame
        motion = None if frame is None else self._since(
            frame.stamp[0] + frame.stamp[1] * 1e-9, now)
        if frame is None or frame.lane is None or motion is None:
            return None, None
        lane = lane_in_frame(frame.lane, motion)
        if not self.new_row_frame:
            return lane, None
        self.new_row_frame = False
        borders = lane_in_frame(frame.borders, motion) if frame.borders is not None else None
        obstacles = to_frame(frame.obstacles, motion) if len(frame.obstacles) else (
            frame.obstacles)
        return lane, RowCorridor(borders, obstacles)

    def _detections_now(self, pending: list[tuple[float, TargetDetection]], now: float
                        ) -> list[TargetDetection]:
        moved = []
        for stamp, detection in pending:
            motion = self._since(stamp, now)
            if motion is None:
                continue
            x, y, z = detection.position
            x, y = point_to_frame(x, y, motion)
            moved.append(replace(detection, position=(float(x), float(y), z)))
        return moved

    def _on_mission(self, message: String) -> None:
        if message.data != self.mission and message.data != APPROACH_MISSION:
            self.approach.cancel()
        self.mission = message.data

    def _on_timer(self) -> None:
        pending, self.pending = self.pending, []
        self.ticks += 1
        if self.mission != APPROACH_MISSION:
            pending = []  # never start (or mark visited) a target the mission ignores
        if self.approach.state.value == "idle" and not pending and self.ticks % 4:
            return  # nothing seen, nothing to do: report at 5 Hz, leave the CPU to the others
        now = self._ros_now()
        lane, corridor = self._row_now(now)
        output = self.approach.update(time.monotonic(), self._detections_now(pending, now),
                                      self.applied, lane=lane, corridor=corridor,
                                      measured_motion=self._measured_motion(now))
        linear, angular = output.command
        if not (math.isfinite(linear) and math.isfinite(angular)):
            linear, angular = 0.0, 0.0
        header = make_header(self.parameters.values["base_frame"],
                             self.get_clock().now().to_msg())
        self.command_publisher.publish(make_twist_stamped(linear, angular, header))
        state = output.state.value
        self.state_publisher.publish(String(data=state))
        if state != self.last_state:
            event = f" ({output.event})" if output.event else ""
            stop = f" at stand-off {output.stand_off:.3f} m" if state == "holding" else ""
            self.get_logger().info(
                f"approach {self.last_state or 'start'} -> {state}{event}{stop}")
            self.last_state = state
        self._log_stop_pose(output)
        if output.goal is not None and np.all(np.isfinite(output.goal)):
            goal = PointStamped(header=header)
            goal.point.x, goal.point.y = float(output.goal[0]), float(output.goal[1])
            self.goal_publisher.publish(goal)

    def _log_stop_pose(self, output: ApproachOutput) -> None:
        """Once per target and kind: where the stop pose went when it left the nominal."""
        key = (output.target_id, output.stop_pose)
        if output.stop_pose in ("", StopPose.NOMINAL) or key in self.logged_stop_poses:
            return
        self.logged_stop_poses.add(key)
        nominal = self.approach.config.stand_off
        if output.stop_pose == StopPose.CLAMPED:
            self.get_logger().info(
                f"stop pose clamped into the lane: stand-off {output.stand_off:.2f} m instead "
                f"of {nominal:.2f} m keeps the safety margin to the target and the row")
        elif output.stop_pose == StopPose.INFEASIBLE:
            self.get_logger().warning(
                f"stop pose infeasible: the lane is too narrow for the safety margin on both "
                f"sides; stand-off {output.stand_off:.2f} m (nominal {nominal:.2f} m) leaves "
                f"equal gaps to the target and the far row border")


def main(args: list[str] | None = None) -> None:
    run_node(TargetApproachNode, args)


if __name__ == "__main__":
    main()
