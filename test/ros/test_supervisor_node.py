"""The supervisor node through real DDS: forwarding, clamping, stop/start, emergency stop."""

import time

import pytest
from geometry_msgs.msg import PolygonStamped, Twist, TwistStamped
from rclpy.parameter import Parameter
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from conftest import spin_until
from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.nodes.supervisor import SupervisorNode, clamp_command
from vineyard_nav.ros.messages import lane_to_polygon, make_header, make_twist_stamped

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
        self.estop = self.peer.create_publisher(Bool, "emergency_stop", 10)

    def drive(self, seconds: float, linear=0.3, angular=0.1, status="ok"):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.status.publish(String(data=status))
            header = make_header("base_link", self.peer.get_clock().now().to_msg())
            self.borders.publish(lane_to_polygon(STRAIGHT_ROW, header))
            self.nmpc.publish(make_twist_stamped(linear, angular, header))
            spin_until(self.executor, lambda: False, timeout=1 / 15)

    def call(self, service: str) -> Trigger.Response:
        client = self.peer.create_client(Trigger, f"/supervisor/{service}")
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(Trigger.Request())
        assert spin_until(self.executor, future.done, timeout=5.0)
        return future.result()


def test_clamp_command_never_exceeds_limits_or_passes_nan():
    values = {"min_linear_speed": 0.0, "max_linear_speed": 0.4, "max_angular_speed": 0.5}
    assert clamp_command(3.0, -9.0, values) == (0.4, -0.5)
    assert clamp_command(-1.0, 0.2, values) == (0.0, 0.2)
    assert clamp_command(float("nan"), 0.2, values) == (0.0, 0.0)


def test_forwards_clamped_nmpc_command_only_when_started(executor, ros_context):
    rig = Rig(executor, ros_context, max_linear_speed=0.4)
    assert spin_until(executor, lambda: rig.peer.count_publishers("cmd_vel") > 0)
    rig.drive(0.5, linear=0.9)
    assert rig.commands and all(c.linear.x == 0.0 for c in rig.commands)  # idle: zeros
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
    rig.drive(0.3)
    assert rig.commands and all(c.linear.x == 0.0 for c in rig.commands)
    assert "idle" in rig.states and "traverse row" in rig.states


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
    assert all(c.linear.x == 0.0 for c in rig.commands)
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
