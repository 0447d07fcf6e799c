"""simulator: a synthetic vineyard that behaves like the rover on the other end of DDS.

Publishes the camera at camera_rate in wall-clock time (realsense2_camera layout and
optical frame, optionally the depth image + CameraInfo), a VLP-16-like cloud at the lidar's
rate when asked for or when the scenario's sensor is the lidar (frame velodyne),
takes cmd_vel (Twist or TwistStamped), integrates the rover at physics_rate, publishes the
base's wheel odometry (nav_msgs/Odometry on platform/odom/filtered, odom -> base_link, with
drift) and records ground truth: sim/ground_truth (nav_msgs/Odometry, world frame) and
sim/outcome (std_msgs/String: running, goal_reached, collision). Faults can be injected at
runtime through parameters: stream faults (blackout, frozen stream, dropped frames, added
latency), frames that arrive spoiled (no valid depth, a near occluder, a partly covered
lens) and lost or corrupt odometry.
"""

from __future__ import annotations

import array
import math
import threading
import time
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from std_msgs.msg import String

from vineyard_nav.core.geometry import LaneMode
from vineyard_nav.parameters import ParameterSpec
from vineyard_nav.paths import scenario_file
from vineyard_nav.ros.messages import make_header, realsense_cloud
from vineyard_nav.ros.node_tools import (
    GraphNode,
    external_subscription_events,
    run_node,
    stamp_nanoseconds,
)
from vineyard_nav.ros.parameters import ParameterSet
from vineyard_nav.sim.camera import organised_cloud
from vineyard_nav.sim.faults import SensorFaults
from vineyard_nav.sim.node_messages import (
    LIDAR_FRAME,
    camera_info,
    depth_image,
    lidar_cloud,
    odometry_message,
)
from vineyard_nav.sim.periodic import PeriodicThread
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.simulation import Simulation

SPECS = (
    ParameterSpec("scenario", "straight_1p5",
                  "Scenario name in config/scenarios, or a path to a scenario YAML.",
                  read_only=True),
    ParameterSpec("seed", -1, "World seed; -1 keeps the scenario's own.", -1, 1_000_000,
                  read_only=True),
    ParameterSpec("camera_rate", 15.0, "Camera frames per second (wall clock).", 1.0, 90.0),
    ParameterSpec("physics_rate", 50.0, "Rover integration rate [Hz].", 10.0, 500.0),
    ParameterSpec("cmd_vel_topic", "cmd_vel", "Velocity command input."),
    ParameterSpec("cmd_vel_stamped", False, "Take TwistStamped instead of Twist.",
                  read_only=True),
    ParameterSpec("cloud_topic", "/camera/camera/depth/color/points", "PointCloud2 output."),
    ParameterSpec("camera_frame", "camera_depth_optical_frame", "Frame id of camera outputs."),
    ParameterSpec("publish_cloud", True, "Publish the camera point cloud."),
    ParameterSpec("publish_depth", False, "Publish the depth image and CameraInfo too."),
    ParameterSpec("depth_topic", "/camera/camera/depth/image_rect_raw", "Depth image output."),
    ParameterSpec("camera_info_topic", "/camera/camera/depth/camera_info", "CameraInfo output."),
    ParameterSpec("publish_lidar", False,
                  "Publish the scenario's lidar (VLP-16-like organised cloud) at its rate; "
                  "always on when the scenario's sensor is the lidar."),
    ParameterSpec("lidar_topic", "/velodyne_points", "Lidar PointCloud2 output."),
    ParameterSpec("fault_blackout", False, "Fault: publish no camera or lidar data at all."),
    ParameterSpec("fault_freeze", False,
                  "Fault: republish the last cloud and scan, stamp and all."),
    ParameterSpec("fault_drop_fraction", 0.0, "Fault: fraction of frames dropped.", 0.0, 1.0),
    ParameterSpec("fault_latency", 0.0, "Fault: extra delay before a frame is published [s].",
                  0.0, 5.0),
    ParameterSpec("fault_invalid_depth", False,
                  "Fault: frames keep coming but every depth value is invalid (empty cloud, "
                  "all-zero depth image, no lidar returns)."),
    ParameterSpec("fault_near_occlusion", False,
                  "Fault: an object 0.3 m in front of the lens fills the camera's view, "
                  "inside its minimum range (and blocks the lidar's forward beams)."),
    ParameterSpec("fault_occluded_fraction", 0.0,
                  "Fault: share of the image covered on the lens, from the bottom up (the "
                  "lidar's lowest rings).", 0.0, 1.0),
    ParameterSpec("organised_cloud", False,
                  "Publish the camera cloud organised, height x width with NaN for no data, as "
                  "realsense2_camera's pointcloud.ordered_pc."),
    ParameterSpec("odom_topic", "platform/odom/filtered",
                  "Wheel odometry output (relative, as on a Clearpath Jazzy robot).",
                  read_only=True),
    ParameterSpec("odom_rate", 50.0,
                  "Odometry messages per second, sent from the physics step (at most "
                  "physics_rate).", 1.0, 500.0),
    ParameterSpec("fault_odometry_lost", False, "Fault: publish no odometry."),
    ParameterSpec("fault_odometry_nan", False, "Fault: publish NaN in odometry pose and twist."),
)


def load_scenario(name: str, seed: int) -> Scenario:
    scenario = Scenario.from_yaml(scenario_file(name))
    return replace(scenario, seed=seed) if seed >= 0 else scenario


class SimulatorNode(GraphNode):
    def __init__(self, scenario: Scenario | None = None, start: bool = True,
                 **node_options: Any) -> None:
        """start=False leaves the world still until start(): a harness that starts the node
        graph first sends no frames before the nodes exist, and forks their processes while
        no rendering thread runs."""
        super().__init__("simulator", **node_options)
        self.parameters = ParameterSet(self, SPECS)
        values = self.parameters.values
        self.scenario = scenario or load_scenario(values["scenario"], values["seed"])
        self.simulation = Simulation.from_scenario(self.scenario,
                                                   with_lidar=values["publish_lidar"])
        # With sensor: lidar the lidar is what the rover navigates by: always published.
        self.lidar_is_main = self.scenario.sensor == "lidar"
        self.world = self.simulation.world
        self.goal = self.world.goal(self.world.lane_mode)
        self.goal_progress = float(self.world.progress(*self.goal))
        self.outcome = "running"
        self.goal_time: float | None = None
        self.started = time.monotonic()
        self.last_physics = self.started
        self.pending: tuple[float, float, float] | None = None
        self.pending_lock = threading.Lock()  # commands arrive on the executor's thread
        self.world_started = False
        self.stopped_at: float | None = None
        self.commands_received = 0
        self.command_log: list[tuple[float, float, float]] = []  # (v, omega, time)
        self.frames_published = 0
        # Capture stamp to publish [ms] per frame: the ray cast and encoding, which the
        # supervisor's cloud-to-command latency includes (it starts at the stamp).
        self.frame_delays = array.array("d")
        self.last_message: PointCloud2 | None = None
        self.scans_published = 0
        self.scan_delays = array.array("d")
        self.last_scan: PointCloud2 | None = None
        self.delayed: deque[tuple[float, str, list]] = deque()
        self.rng = np.random.default_rng(self.scenario.seed + 7)
        self.lidar_rng = np.random.default_rng(self.scenario.seed + 11)
        self.cloud_publisher = self.create_publisher(PointCloud2, values["cloud_topic"], 10)
        self.depth_publisher = self.create_publisher(Image, values["depth_topic"], 10)
        self.info_publisher = self.create_publisher(CameraInfo, values["camera_info_topic"], 10)
        self.lidar_publisher = self.create_publisher(PointCloud2, values["lidar_topic"], 10)
        self.truth_publisher = self.create_publisher(Odometry, "sim/ground_truth", 10)
        self.odometry_publisher = self.create_publisher(Odometry, values["odom_topic"], 10)
        self.odometry_due = 0.0
        self.odometry_published = 0
        self.outcome_publisher = self.create_publisher(String, "sim/outcome", 10)
        kind = TwistStamped if values["cmd_vel_stamped"] else Twist
        self.create_subscription(kind, values["cmd_vel_topic"], self._on_command, 10,
                                 event_callbacks=external_subscription_events())
        # Physics and sensors on threads of their own: the rover keeps moving and taking
        # commands while a frame renders (20-40 ms of CPU), as a real rover's wheels do while
        # its camera exposes; see PeriodicThread for why not rclpy timers.
        self.threads = [
            PeriodicThread("sim-physics", lambda: self.parameters.values["physics_rate"],
                           self._on_physics, self._on_thread_error),
            PeriodicThread("sim-camera", lambda: self.parameters.values["camera_rate"],
                           self._on_camera, self._on_thread_error),
        ]
        if self.simulation.lidar is not None:
            self.threads.append(PeriodicThread("sim-lidar", lambda: self.scenario.lidar.rate,
                                               self._on_lidar, self._on_thread_error))
        sensor = (f"lidar {self.scenario.lidar.rings} rings at {self.scenario.lidar.rate} Hz"
                  if self.lidar_is_main else
                  f"camera {self.simulation.camera.model.width}x"
                  f"{self.simulation.camera.model.height} at {values['camera_rate']} Hz")
        self.get_logger().info(
            f"simulating '{self.scenario.name}' (seed {self.scenario.seed}, "
            f"{self.scenario.rover}, {sensor}); goal {self.goal_progress:.1f} m along the row")
        if start:
            self.start()

    def start(self) -> None:
        """Set the rover's clock and camera going; only the first call does anything."""
        if self.world_started:
            return
        self.world_started = True
        # The world's clock starts now (nothing has stepped yet), so rates count from here.
        self.started = self.last_physics = time.monotonic()
        for thread in self.threads:
            thread.start()

    def stop(self) -> None:
        """Stop physics and camera; before the context shuts down, or they publish into it."""
        for thread in self.threads:
            thread.stop()
        if self.world_started and self.stopped_at is None:
            self.stopped_at = time.monotonic()

    def run_time(self) -> float:
        """How long the world has run [s]: from start() to stop() (or to now)."""
        if not self.world_started:
            return 0.0
        end = self.stopped_at if self.stopped_at is not None else time.monotonic()
        return end - self.started

    def timekeeping_threads(self) -> set[int]:
        """Thread ids that must keep time (the physics), unlike rendering, which may wait."""
        native_id = self.threads[0].native_id
        return set() if native_id is None else {native_id}

    def destroy_node(self) -> None:
        self.stop()
        super().destroy_node()

    def _on_thread_error(self, error: Exception) -> None:
        if not self.context.ok():
            self.stop()  # shutting down: the next publish would fail the same way
            return
        self.get_logger().error(f"simulator step failed ({type(error).__name__}: {error})",
                                throttle_duration_sec=2.0)

    # Time and rover ----------------------------------------------------------------------
    def elapsed(self) -> float:
        return time.monotonic() - self.started

    def _on_command(self, message: Twist | TwistStamped) -> None:
        twist = message.twist if isinstance(message, TwistStamped) else message
        linear, angular = twist.linear.x, twist.angular.z
        if not (math.isfinite(linear) and math.isfinite(angular)):
            self.get_logger().error("received a non-finite cmd_vel", throttle_duration_sec=1.0)
            return
        self.commands_received += 1
        command = (linear, angular, self.elapsed())
        with self.pending_lock:
            self.pending = command
        self.command_log.append(command)

    def _on_physics(self) -> None:
        now = time.monotonic()
        dt = now - self.last_physics
        if dt <= 0.0:
            return
        self.last_physics = now
        with self.pending_lock:
            command, self.pending = self.pending, None
        if command is None:
            state = self.simulation.step(None, None, dt, self.elapsed())
        else:
            state = self.simulation.step(command[0], command[1], dt, self.elapsed(),
                                         command_time=command[2])
        self._update_outcome(state)
        self.truth_publisher.publish(self._odometry(state))
        self._publish_wheel_odometry(state.time, dt)
        if self.delayed:
            self._flush_delayed()

    def _update_outcome(self, state) -> None:
        if state.collision and self.outcome != "collision":
            hit = ", ".join(sorted(self.simulation.rover.collided_with))
            self.get_logger().error(f"collision with {hit}")
            self.outcome = "collision"
        elif self.outcome == "running" and self.world.progress(state.x, state.y) >= (
                self.goal_progress):
            self.outcome = "goal_reached"
            self.goal_time = state.time
            self.get_logger().info(f"goal reached after {state.time:.1f} s")
        self.outcome_publisher.publish(String(data=self.outcome))

    def _odometry(self, state) -> Odometry:
        message = Odometry()
        message.header = make_header("world", self.get_clock().now().to_msg())
        message.child_frame_id = "base_link"
        message.pose.pose.position.x, message.pose.pose.position.y = state.x, state.y
        message.pose.pose.position.z = state.z
        message.pose.pose.orientation.z = math.sin(state.yaw / 2.0)
        message.pose.pose.orientation.w = math.cos(state.yaw / 2.0)
        message.twist.twist.linear.x, message.twist.twist.angular.z = state.v, state.omega
        return message

    def _publish_wheel_odometry(self, now: float, dt: float) -> None:
        """At odom_rate: a tick publishes when the next message falls due before the middle of
        the following tick, so equal odometry and physics rates publish every tick."""
        values = self.parameters.values
        sample = self.simulation.odometry_sample()
        if sample is None or now + 0.5 * dt < self.odometry_due:
            return
        self.odometry_due = max(self.odometry_due + 1.0 / values["odom_rate"], now)
        if values["fault_odometry_lost"]:
            return
        stamp = self.get_clock().now().to_msg()
        self.odometry_publisher.publish(
            odometry_message(sample, stamp, corrupt=values["fault_odometry_nan"]))
        self.odometry_published += 1

    # Sensors -----------------------------------------------------------------------------
    def _on_camera(self) -> None:
        values = self.parameters.values
        if values["fault_blackout"]:
            return
        if values["fault_freeze"] and self.last_message is not None:
            self._emit([(self.cloud_publisher, self.last_message)])
            return
        if self.rng.random() < values["fault_drop_fraction"]:
            return
        if not (values["publish_cloud"] or values["publish_depth"]):
            return
        header = make_header(values["camera_frame"], self.get_clock().now().to_msg())
        frame = self.simulation.capture(with_images=values["publish_depth"],
                                        faults=self.sensor_faults())
        model = self.simulation.camera.model
        messages = []
        if values["publish_cloud"]:
            if values["organised_cloud"]:
                points, rgb = organised_cloud(frame, model)
                cloud = realsense_cloud(points, rgb, header, height=model.height)
            else:
                cloud = realsense_cloud(frame.points, frame.rgb, header)
            self.last_message = cloud
            messages.append((self.cloud_publisher, cloud))
        if values["publish_depth"]:
            messages.append((self.info_publisher,
                             camera_info(frame, header, model.height, model.width)))
            messages.append((self.depth_publisher, depth_image(frame, header)))
        self._emit(messages)

    def _on_lidar(self) -> None:
        """A scan per revolution, under the same stream faults as the camera's frames."""
        values = self.parameters.values
        if not (values["publish_lidar"] or self.lidar_is_main):
            return
        if values["fault_blackout"]:
            return
        if values["fault_freeze"] and self.last_scan is not None:
            self._emit([(self.lidar_publisher, self.last_scan)], "lidar")
            return
        if self.lidar_rng.random() < values["fault_drop_fraction"]:
            return
        header = make_header(LIDAR_FRAME, self.get_clock().now().to_msg())
        self.last_scan = lidar_cloud(self.simulation.scan(self.sensor_faults()), header)
        self._emit([(self.lidar_publisher, self.last_scan)], "lidar")

    def sensor_faults(self) -> SensorFaults:
        """The faults that spoil frames without stopping them, as the parameters set now."""
        values = self.parameters.values
        return SensorFaults(values["fault_invalid_depth"], values["fault_near_occlusion"],
                            values["fault_occluded_fraction"])

    def _emit(self, messages: list, stream: str = "camera") -> None:
        latency = self.parameters.values["fault_latency"]
        if latency > 0.0:
            self.delayed.append((time.monotonic() + latency, stream, messages))
            return
        self._publish(messages, stream)

    def _flush_delayed(self) -> None:
        now = time.monotonic()
        while self.delayed and self.delayed[0][0] <= now:
            _, stream, messages = self.delayed.popleft()
            self._publish(messages, stream)

    def _publish(self, messages: list, stream: str) -> None:
        for publisher, message in messages:
            publisher.publish(message)
        if stream == "lidar":
            self.scans_published += 1
            self._note_delay(messages, self.scan_delays)
        else:
            self.frames_published += 1
            self._note_delay(messages, self.frame_delays)

    def _note_delay(self, messages: list, delays: array.array) -> None:
        if not messages:
            return
        stamp = messages[0][1].header.stamp
        now = self.get_clock().now().nanoseconds
        delays.append((now - stamp_nanoseconds(stamp)) * 1e-6)

    # Ground truth for the evaluation -------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.outcome != "running"

    def lane_mode(self) -> LaneMode:
        return self.world.lane_mode


def main(args: list[str] | None = None) -> None:
    run_node(SimulatorNode, args)


if __name__ == "__main__":
    main()
