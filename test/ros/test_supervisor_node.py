"""The supervisor node through real DDS: forwarding, clamping, the collision guard on the
raw cloud, stop/start (silent when no mission runs), emergency stops."""

import time

import numpy as np
import pytest
from geometry_msgs.msg import PolygonStamped, Twist, TwistStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from conftest import spin_until
from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.nodes.supervisor import SupervisorNode
from vineyard_nav.ros.messages import (
    lane_to_polygon,
    make_header,
    make_twist_stamped,
    realsense_cloud,
)
from vineyard_nav.sim.frames import realistic_row_frame

CAMERA_TOPIC = "/camera/camera/depth/color/points"

STRAIGHT_ROW = Lane(Line(0.0, 0.75), Line(0.0, -0.75))  # along the rover's heading


class Rig:
    def __init__(self, executor, context, **overrides):
        parameters = [Parameter(k, value=v) for k, v in overrides.items()]
        self.supervisor = SupervisorNode(context=context, parameter_overrides=parameters)
        from rclpy.node import Node

        self.peer = Node("peer", context=context)
        executor.add_node(self.supervisor)
        executor.add_node(self.peer)
        self.executor = executor
        self.commands: list[Twist] = []
        self.states: list[str] = []
        self.peer.create_subscription(Twist, "cmd_vel", self.commands.append, 10)
        self.peer.create_subscription(String, "supervisor/state",
                                      lambda m: self.states.append(m.data), 10)
        self.status = self.peer.create_publisher(String, "row/status", 10)
        self.borders = self.peer.create_publisher(PolygonStamped, "row/borders", 10)
        self.nmpc = self.peer.create_publisher(TwistStamped, "nmpc/cmd_vel", 10)
        self.nmpc_status = self.peer.create_publisher(String, "nmpc/status", 10)
        self.estop = self.peer.create_publisher(Bool, "emergency_stop", 10)
        self.platform_estop = self.peer.create_publisher(Bool, "platform/emergency_stop", 10)
        self.camera = self.peer.create_publisher(PointCloud2, CAMERA_TOPIC, 10)
        self.points, self.rgb, _ = realistic_row_frame()

    def drive(self, seconds: float, linear=0.3, angular=0.1, status="ok", camera=True,
              nmpc_status=None):
        """Row frames at 15 Hz: the camera's cloud (an open row ahead), the row detector's
        status and borders, the NMPC's command (and its state, when given)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            now = self.peer.get_clock().now().to_msg()
            if camera:
                self.camera.publish(realsense_cloud(
                    self.points, self.rgb, make_header("camera_depth_optical_frame", now)))
            self.status.publish(String(data=status))
            header = make_header("base_link", now)
            self.borders.publish(lane_to_polygon(STRAIGHT_ROW, header))
            self.nmpc.publish(make_twist_stamped(linear, angular, header))
            if nmpc_status is not None:
                self.nmpc_status.publish(String(data=nmpc_status))
            spin_until(self.executor, lambda: False, timeout=1 / 15)

    def call(self, service: str) -> Trigger.Response:
        client = self.peer.create_client(Trigger, f"/supervisor/{service}")
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(Trigger.Request())
        assert spin_until(self.executor, future.done, timeout=5.0)
        return future.result()


def test_forwards_clamped_nmpc_command_only_when_started(executor, ros_context):
    rig = Rig(executor, ros_context, max_linear_speed=0.4)
    assert spin_until(executor, lambda: rig.peer.count_publishers("cmd_vel") > 0)
    rig.drive(0.5, linear=0.9)
    assert not rig.commands  # idle: silent, so other cmd_vel publishers can drive
    assert rig.call("start").success
    rig.commands.clear()
    rig.drive(0.6, linear=0.9)
    moving = [c for c in rig.commands if c.linear.x > 0]
    assert moving and max(c.linear.x for c in moving) == pytest.approx(0.4)
    assert len(rig.commands) >= 10 * 0.6 * 0.8  # at least ~10 Hz even with 15 Hz input

    rig.commands.clear()
    rig.drive(0.3, status="ok")
    assert rig.call("stop").success
    rig.commands.clear()
    rig.drive(0.6)
    # A few zeros so the robot stops, then silence.
    assert 1 <= len(rig.commands) <= 5
    assert all(c.linear.x == 0.0 and c.angular.z == 0.0 for c in rig.commands)
    assert "idle" in rig.states and "traverse row" in rig.states


def test_without_a_camera_view_the_guard_sends_zero(executor, ros_context):
    """The row detector and NMPC still report a row, but the guard has no frame of its
    own: never move without seeing. Then, past the (shortened) row-end travel, the NMPC's
    lost lane on nmpc/status is the row end: the coast drives on though the NMPC says stop;
    and its no passage holds the rover though the row detector still reports a row."""
    rig = Rig(executor, ros_context, autostart=True, end_of_row_min_travel=0.1)
    assert spin_until(executor, lambda: rig.peer.count_subscribers("nmpc/cmd_vel") > 0)
    assert spin_until(executor, lambda: rig.peer.count_subscribers("nmpc/status") > 0)
    rig.drive(0.6, camera=False)
    assert rig.commands and all(c.linear.x == 0.0 for c in rig.commands)
    rig.drive(0.6)
    assert rig.commands[-1].linear.x > 0
    assert rig.supervisor.state.travelled >= 0.1
    rig.drive(0.5, linear=0.0, angular=0.0, nmpc_status="lane_lost")
    assert spin_until(executor, lambda: "exit row" in rig.states, timeout=2.0)
    rig.drive(0.3, linear=0.0, angular=0.0, nmpc_status="lane_lost")
    assert rig.commands[-1].linear.x > 0 and rig.commands[-1].angular.z == 0.0
    rig.drive(0.3, linear=0.0, angular=0.0, nmpc_status="no_passage")
    assert spin_until(executor, lambda: rig.states[-1] == "no passage", timeout=2.0)
    assert rig.commands[-1].linear.x == 0.0 and rig.commands[-1].angular.z == 0.0


def test_an_empty_cloud_is_blind_and_stops_the_rover(executor, ros_context):
    rig = Rig(executor, ros_context, autostart=True)
    assert spin_until(executor, lambda: rig.peer.count_subscribers("nmpc/cmd_vel") > 0)
    rig.drive(0.5)
    assert rig.commands[-1].linear.x > 0
    rig.points, rig.rgb = rig.points[:0], rig.rgb[:0]
    rig.commands.clear()
    rig.drive(0.5)
    assert rig.commands[-1].linear.x == 0.0
    assert rig.supervisor.forwarder.last_decision.state.value == "blind"


def test_the_platform_emergency_stop_latches_like_ours(executor, ros_context):
    rig = Rig(executor, ros_context, autostart=True)
    assert spin_until(executor, lambda: rig.peer.count_subscribers(
        "platform/emergency_stop") > 0)
    rig.drive(0.5)
    assert rig.commands[-1].linear.x > 0
    rig.platform_estop.publish(Bool(data=True))
    assert spin_until(executor, lambda: rig.supervisor.state.emergency_stop, timeout=2.0)
    spin_until(executor, lambda: False, timeout=0.2)  # commands already in flight
    assert rig.commands[-1].linear.x == 0.0  # the stop zeros went out
    rig.commands.clear()
    rig.drive(0.5)
    assert all(c.linear.x == 0.0 for c in rig.commands)  # and then silence
    assert rig.supervisor.state.emergency_stop


def test_emergency_stop_latches_and_stale_input_zeroes(executor, ros_context):
    rig = Rig(executor, ros_context, autostart=True)
    assert spin_until(executor, lambda: rig.peer.count_subscribers("nmpc/cmd_vel") > 0)
    rig.drive(0.5)
    assert rig.commands[-1].linear.x > 0
    # No more camera frames: the command drops to zero within half a second.
    rig.commands.clear()
    spin_until(executor, lambda: False, timeout=0.6)
    assert rig.commands[-1].linear.x == 0.0
    rig.drive(0.3)
    assert rig.commands[-1].linear.x > 0
    rig.estop.publish(Bool(data=True))
    spin_until(executor, lambda: False, timeout=0.2)
    rig.estop.publish(Bool(data=False))  # releasing the topic does not restart
    rig.commands.clear()
    rig.drive(0.4)
    assert all(c.linear.x == 0.0 for c in rig.commands)  # a few zeros, then silence
    rig.call("start")
    rig.drive(0.4)
    assert rig.commands[-1].linear.x > 0


def test_invalid_parameter_is_rejected_with_reason(executor, ros_context):
    rig = Rig(executor, ros_context)
    results = rig.supervisor.set_parameters([Parameter("mission", value="dance")])
    assert not results[0].successful and "mission must be one of" in results[0].reason
    results = rig.supervisor.set_parameters([Parameter("input_timeout", value=-1.0)])
    assert not results[0].successful and "input_timeout" in results[0].reason
    results = rig.supervisor.set_parameters(
        [Parameter("mission", value="traverse_and_approach")])
    assert results[0].successful
    assert rig.supervisor.state.mission.value == "traverse_and_approach"


def test_a_wall_in_the_raw_cloud_stops_the_rover_whatever_the_nmpc_says(executor,
                                                                        ros_context):
    """The guard reads the camera itself: a wall 2 cm ahead of the bumper stops the rover
    though the row detector and the NMPC (published here as they would) say drive on."""
    rig = Rig(executor, ros_context, autostart=True)
    assert spin_until(executor, lambda: rig.peer.count_subscribers("nmpc/cmd_vel") > 0)
    rig.drive(0.5)
    assert rig.commands[-1].linear.x > 0
    y, z = np.meshgrid(np.linspace(-0.6, 0.6, 120), np.linspace(0.0, 0.8, 80))
    wall_base = np.column_stack([np.full(y.size, 0.27), y.ravel(), z.ravel()])
    # The same wall in the camera's optical frame (camera at 0.25, 0, 0.45, level).
    camera = np.array([0.25, 0.0, 0.45])
    relative = wall_base - camera
    rig.points = np.column_stack([-relative[:, 1], -relative[:, 2], relative[:, 0]]).astype(
        np.float32)
    rig.rgb = np.full((len(rig.points), 3), 128, np.uint8)
    rig.commands.clear()
    rig.drive(0.6)
    assert rig.commands[-1].linear.x == 0.0
    assert rig.supervisor.forwarder.last_decision.state.value == "stopped"


def test_multi_row_progress_is_published_as_json(executor, ros_context):
    import json

    rig = Rig(executor, ros_context, rows_to_traverse=3, first_turn="right", row_skip=1)
    progress: list[dict] = []
    latched = rig.peer.create_subscription(
        String, "supervisor/progress", lambda m: progress.append(json.loads(m.data)),
        rig.supervisor.progress_publisher.qos_profile)
    assert latched is not None
    assert rig.call("start").success
    rig.drive(0.5)
    assert spin_until(executor, lambda: bool(progress), timeout=5.0)
    latest = progress[-1]
    assert latest["rows_to_traverse"] == 3 and latest["row_index"] == 0
    assert latest["phase"] == "in_row" and latest["turn_side"] == "right"
    assert latest["rows_done"] == 0 and not latest["mission_failed"]


def test_commands_are_forwarded_while_the_guard_observes_a_frame(ros_context):
    """The guard's decode and observe run in their own callback group on the second thread
    of the supervisor's executor: a frame being observed does not hold up cmd_vel (with one
    group, nothing was sent until the observe returned)."""
    import threading

    from rclpy.executors import MultiThreadedExecutor

    executor = MultiThreadedExecutor(num_threads=2, context=ros_context)
    rig = Rig(executor, ros_context, autostart=True)
    release = threading.Event()

    def drive_until_moving(timeout: float = 5.0) -> bool:
        """Frames until a forwarded command moves: the best-effort camera cloud (1.4 MB) can
        lose a frame on a loaded loopback, and a guard view gone stale forwards zero."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rig.drive(0.2)
            if rig.commands and rig.commands[-1].linear.x > 0:
                return True
        return False

    try:
        assert spin_until(executor, lambda: rig.peer.count_subscribers("nmpc/cmd_vel") > 0)
        assert spin_until(executor, lambda: rig.peer.count_subscribers(CAMERA_TOPIC) > 0)
        assert drive_until_moving(), rig.commands[-3:]
        observe, entered = rig.supervisor.observer.observe, threading.Event()

        def held_observe(*arguments, **options):
            entered.set()
            release.wait(timeout=5.0)
            return observe(*arguments, **options)

        rig.supervisor.observer.observe = held_observe
        # Camera frames until the guard's thread holds one: the sensor topic is best effort,
        # and under load a single frame can be dropped or skipped by the guard's frame rate.
        deadline = time.monotonic() + 5.0
        while not entered.is_set() and time.monotonic() < deadline:
            rig.drive(0.1)
        assert entered.is_set()
        sent = len(rig.commands)
        rig.drive(0.4, camera=False)
        forwarded_while_observing = len(rig.commands) - sent
        release.set()
        assert forwarded_while_observing >= 3
        # The held frame is then observed and the rover goes on.
        rig.supervisor.observer.observe = observe
        assert drive_until_moving(), rig.commands[-3:]
    finally:
        release.set()
        for node in list(executor.get_nodes()):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
