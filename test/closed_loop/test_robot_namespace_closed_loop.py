"""The whole graph inside a Clearpath robot namespace, through real DDS, as on a J100.

The simulator takes the robot's layout: TwistStamped on /j100_0000/cmd_vel, the camera on
/j100_0000/sensors/camera_0/points in camera_0_depth_optical_frame, odometry on
/j100_0000/platform/odom/filtered, and the platform e-stop on
/j100_0000/platform/emergency_stop. During the run the lane mode is changed on the
supervisor (what `ros2 param set /j100_0000/supervisor lane_mode left` does), the platform
e-stop is pressed and released, and the mission is restarted through the start service.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from geometry_msgs.msg import Twist, TwistStamped
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from closed_loop_runs import drive

NAMESPACE = "j100_0000"
CMD_VEL = f"/{NAMESPACE}/cmd_vel"
CLOUD = f"/{NAMESPACE}/sensors/camera_0/points"
ODOMETRY = f"/{NAMESPACE}/platform/odom/filtered"
EMERGENCY_STOP = f"/{NAMESPACE}/platform/emergency_stop"
CAMERA_FRAME = "camera_0_depth_optical_frame"

ROW = {"name": "namespaced_row", "seed": 5, "rover": "jackal", "lane_mode": "centre",
       "row": {"shape": "straight", "length": 7.0, "spacing": 1.8},
       "plants": {"spacing": 1.1, "jitter": 0.08, "canopy_density": 0.8},
       "start": {"along": 0.5, "offset": 0.1, "heading_deg": 3.0}}

# What a Clearpath robot.yaml gives our nodes: relative topics, resolved in the namespace.
NODE_PARAMETERS = {
    "/**": {"camera_frame": CAMERA_FRAME, "odom_topic": "platform/odom/filtered"},
    "/**/row_detector": {"cloud_topic": "sensors/camera_0/points"},
    "/**/target_detector": {"cloud_topic": "sensors/camera_0/points"},
    "/**/supervisor": {"cloud_topic": "sensors/camera_0/points", "cmd_vel_topic": "cmd_vel",
                       "cmd_vel_stamped": True},
}
SIMULATOR_PARAMETERS = {"cmd_vel_topic": CMD_VEL, "cmd_vel_stamped": True,
                        "cloud_topic": CLOUD, "camera_frame": CAMERA_FRAME,
                        "odom_topic": ODOMETRY}

# Seconds after the rover first moves.
LANE_CHANGE_AT, ESTOP_AT, RELEASE_AT = 2.0, 6.0, 9.0


@dataclass
class Operator:
    """What an operator and the robot's base do during the run, from the graph monitor's
    node: the lane change, the platform e-stop and the restart; and a watch on cmd_vel."""

    moving_since: float | None = None
    lane_set: bool = False
    lane_reply: object = None  # future of the row detector's get_parameters
    detector_lane_mode: str | None = None
    estop_time: float | None = None
    release_time: float | None = None
    start_reply: object = None
    stamped_commands: list[tuple[float, float, float]] = field(default_factory=list)
    bare_commands: int = 0  # Twist messages on the un-namespaced /cmd_vel
    root_publishers: set[str] = field(default_factory=set)
    cmd_vel_types: set[str] = field(default_factory=set)
    readers: dict[str, set[str]] = field(default_factory=dict)  # topic -> subscribing nodes
    ready: bool = False

    def _setup(self, monitor) -> None:
        self.lane_client = monitor.create_client(SetParameters,
                                                 f"/{NAMESPACE}/supervisor/set_parameters")
        self.detector_client = monitor.create_client(
            GetParameters, f"/{NAMESPACE}/row_detector/get_parameters")
        self.start_client = monitor.create_client(Trigger, f"/{NAMESPACE}/supervisor/start")
        self.estop = monitor.create_publisher(Bool, EMERGENCY_STOP, 10)
        monitor.create_subscription(TwistStamped, CMD_VEL, self._on_stamped, 50)
        monitor.create_subscription(Twist, "/cmd_vel", self._on_bare, 50)
        self.ready = True

    def _on_stamped(self, message: TwistStamped) -> None:
        stamp = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
        self.stamped_commands.append((message.twist.linear.x, message.twist.angular.z, stamp))

    def _on_bare(self, message: Twist) -> None:
        self.bare_commands += 1

    def _ask_the_row_detector(self) -> None:
        """Read the row detector's lane_mode (`ros2 param get`) until it says left."""
        if self.lane_reply is not None and not self.lane_reply.done():
            return
        if self.lane_reply is not None and self.lane_reply.result() is not None:
            self.detector_lane_mode = self.lane_reply.result().values[0].string_value
        if self.detector_lane_mode != "left":
            self.lane_reply = self.detector_client.call_async(
                GetParameters.Request(names=["lane_mode"]))

    def __call__(self, elapsed: float, graph, simulator, monitor) -> None:
        if not self.ready:
            self._setup(monitor)
        for info in monitor.get_publishers_info_by_topic("/cmd_vel"):
            self.root_publishers.add(info.node_name)
        self.cmd_vel_types.update(info.topic_type
                                  for info in monitor.get_publishers_info_by_topic(CMD_VEL))
        for topic in (CLOUD, ODOMETRY, EMERGENCY_STOP):
            self.readers.setdefault(topic, set()).update(
                f"{info.node_namespace}/{info.node_name}"
                for info in monitor.get_subscriptions_info_by_topic(topic))
        if self.moving_since is None:
            if abs(simulator.simulation.rover.state.v) > 0.05:
                self.moving_since = elapsed
            return
        since = elapsed - self.moving_since
        if since >= LANE_CHANGE_AT and not self.lane_set and self.lane_client.service_is_ready():
            self.lane_client.call_async(SetParameters.Request(parameters=[
                Parameter("lane_mode", value="left").to_parameter_msg()]))
            self.lane_set = True
        elif self.lane_set and self.detector_lane_mode != "left":
            self._ask_the_row_detector()
        if since >= ESTOP_AT and self.estop_time is None:
            self.estop.publish(Bool(data=True))
            self.estop_time = simulator.elapsed()
        elif since >= RELEASE_AT and self.release_time is None:
            self.estop.publish(Bool(data=False))
            self.start_reply = self.start_client.call_async(Trigger.Request())
            self.release_time = simulator.elapsed()


@pytest.fixture(scope="module")
def namespaced_run(tmp_path_factory):
    operator = Operator()
    result = drive(ROW, tmp_path_factory.mktemp("namespaced"), timeout=150.0,
                   namespace=NAMESPACE, node_parameters=NODE_PARAMETERS,
                   simulator_parameters=SIMULATOR_PARAMETERS, on_tick=operator)
    return result, operator


def test_the_rover_traverses_the_row_in_its_namespace(namespaced_run):
    result, operator = namespaced_run
    assert result.outcome == "goal_reached", (result.events, result.metrics)
    assert not result.metrics["collided"], result.metrics
    assert operator.moving_since is not None


def test_every_command_is_a_finite_twist_stamped_within_the_limits(namespaced_run):
    result, operator = namespaced_run
    assert operator.cmd_vel_types == {"geometry_msgs/msg/TwistStamped"}
    commands = np.array(operator.stamped_commands, dtype=float).reshape(-1, 3)
    assert len(commands) > 100 and len(result.commands) > 100
    assert np.isfinite(commands).all()
    assert (commands[:, 0] >= 0.0).all() and (commands[:, 0] <= 0.4 + 1e-9).all()
    assert (np.abs(commands[:, 1]) <= 0.5 + 1e-9).all()
    assert (commands[:, 2] > 0.0).all()  # stamped with now(), as twist_mux expects


def test_nothing_reaches_the_un_namespaced_cmd_vel(namespaced_run):
    _, operator = namespaced_run
    assert operator.bare_commands == 0
    assert operator.root_publishers == set()


def test_the_lane_change_reaches_the_row_detector(namespaced_run):
    _, operator = namespaced_run
    assert operator.lane_set
    assert operator.detector_lane_mode == "left"


def test_the_platform_emergency_stop_stops_the_rover_and_a_start_resumes_it(namespaced_run):
    result, operator = namespaced_run
    assert operator.estop_time is not None and operator.release_time is not None
    assert operator.start_reply is not None and operator.start_reply.done()
    assert operator.start_reply.result().success
    time, speed = result.samples["time"], result.samples["v"]
    stopping = (time >= operator.estop_time) & (time < operator.estop_time + 0.5)
    assert np.abs(speed[stopping]).max() > 0.05  # it was driving when the stop came
    halted = (time >= operator.estop_time + 0.5) & (time < operator.release_time)
    assert halted.any() and np.abs(speed[halted]).max() < 0.02, speed[halted]
    after = time >= operator.release_time
    assert np.abs(speed[after]).max() > 0.1  # driving again after the start
    zero_commands = [t for v, w, t in result.commands
                     if t >= operator.estop_time and v == 0.0 and w == 0.0]
    assert zero_commands and zero_commands[0] - operator.estop_time < 0.5
    assert not math.isnan(result.metrics["v_avg"])


def test_the_nodes_read_the_robot_topics_and_the_camera_pose_comes_from_the_parameters(
        namespaced_run):
    result, operator = namespaced_run
    robot = f"/{NAMESPACE}"
    assert {f"{robot}/row_detector", f"{robot}/supervisor"} <= operator.readers[CLOUD]
    assert {f"{robot}/row_detector", f"{robot}/nmpc_controller",
            f"{robot}/supervisor"} <= operator.readers[ODOMETRY]
    assert f"{robot}/supervisor" in operator.readers[EMERGENCY_STOP]
    # No tf2_ros in the wheels: the camera_* parameters place the Clearpath camera frame.
    log = (result.plot.parent / "logs" / "row_detector.log").read_text()
    assert f"sensor pose of '{CAMERA_FRAME}' in 'base_link' from camera_* parameters" in log
