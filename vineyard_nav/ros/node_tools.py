"""The few pieces of ROS plumbing every node of ours shares."""

from __future__ import annotations

import math
import sys
import threading
from collections.abc import Callable
from typing import Any

import rclpy
import rclpy.logging
from rclpy._rclpy_pybind11 import RCLError
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from vineyard_nav.bringup_plan import PARAMETER_ERROR_EXIT_CODE
from vineyard_nav.parameters import ParameterSpec
from vineyard_nav.ros.parameters import ParameterError

QOS = (
    ParameterSpec("qos_reliability", "reliable",
                  "Input subscription reliability; realsense2_camera publishes reliable, and "
                  "best effort loses most large frames over DDS.",
                  choices=("reliable", "best_effort")),
    ParameterSpec("qos_depth", 2, "Input subscription queue depth (small keeps latency low).",
                  1, 100),
)


class GraphNode(Node):
    """Base of our nodes: endpoints without rclpy's default QoS-event handlers.

    By default rclpy gives every publisher and subscription an incompatible-QoS and an
    incompatible-type handler: two waitables per endpoint that every executor wake-up walks
    in Python. With 9 subscriptions and 6 publishers (the supervisor) a wake-up cost 1.08 ms
    of CPU with them and 0.56 ms without, and our nodes wake 50-150 times a second. Between
    our own nodes QoS and types are ours and match; the endpoints that face other software
    (the camera, cmd_vel, the emergency stop) pass event_callbacks=external_*_events() and
    keep the warnings.
    """

    def create_subscription(self, *args: Any,
                            event_callbacks: SubscriptionEventCallbacks | None = None,
                            **kwargs: Any):
        return super().create_subscription(
            *args, event_callbacks=event_callbacks or SubscriptionEventCallbacks(
                use_default_callbacks=False), **kwargs)

    def create_publisher(self, *args: Any,
                         event_callbacks: PublisherEventCallbacks | None = None, **kwargs: Any):
        return super().create_publisher(
            *args, event_callbacks=event_callbacks or PublisherEventCallbacks(
                use_default_callbacks=False), **kwargs)


def external_subscription_events() -> SubscriptionEventCallbacks:
    """rclpy's defaults: a warning when a driver's QoS or type does not match ours."""
    return SubscriptionEventCallbacks()


def external_publisher_events() -> PublisherEventCallbacks:
    return PublisherEventCallbacks()


def sensor_qos(reliability: str, depth: int) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if reliability == "best_effort"
        else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def command_qos() -> QoSProfile:
    """Between our own nodes: reliable, newest only."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE)


def latched_qos() -> QoSProfile:
    """For states a late joiner must still see (emergency stop, mission state)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def stamp_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_nanoseconds(stamp) -> int:
    """Exact, so that it can key one frame's messages across topics."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def applied_command(node: Node, message) -> tuple[float, float, float] | None:
    """(send time, linear, angular) of a supervisor/command TwistStamped; None if not finite.

    The send time, not our receive time: the receiver may have been busy when it arrived,
    and dead reckoning needs when the wheels got the command. An unstamped message counts
    as sent now.
    """
    linear, angular = message.twist.linear.x, message.twist.angular.z
    if not (math.isfinite(linear) and math.isfinite(angular)):
        return None
    sent = stamp_seconds(message.header.stamp)
    return (sent if sent > 0.0 else node.get_clock().now().nanoseconds * 1e-9,
            linear, angular)


def subscribe_odometry(node: Node, topic: str, odometer) -> None:
    """Feed a nav_msgs/Odometry topic's body twists into an Odometer (nothing when topic is
    empty); a message with NaN or an absurd speed is logged and ignored."""
    if not topic:
        return
    from nav_msgs.msg import Odometry

    def on_odometry(message: Odometry) -> None:
        twist = message.twist.twist
        stamp = stamp_seconds(message.header.stamp) or node.get_clock().now().nanoseconds * 1e-9
        reason = odometer.add_odometry(stamp, twist.linear.x, twist.angular.z)
        if reason is not None:
            node.get_logger().warning(f"{reason} on {topic}: ignored, motion from the commands "
                                      "sent", throttle_duration_sec=5.0)

    node.create_subscription(Odometry, topic, on_odometry, 10,
                             event_callbacks=external_subscription_events())


class SharedOdometer:
    """An Odometer whose every call holds one lock: the supervisor's collision guard reads
    the motion history on its own executor thread while the forwarder and the odometry
    subscription write it on the other."""

    def __init__(self, odometer) -> None:
        self._odometer = odometer
        self._lock = threading.Lock()

    def add_odometry(self, time: float, linear: float, angular: float) -> str | None:
        with self._lock:
            return self._odometer.add_odometry(time, linear, angular)

    def add_command(self, time: float, linear: float, angular: float) -> None:
        with self._lock:
            self._odometer.add_command(time, linear, angular)

    def motion(self, start: float, end: float):
        with self._lock:
            return self._odometer.motion(start, end)

    def distance(self, start: float, end: float) -> float:
        with self._lock:
            return self._odometer.distance(start, end)

    def source(self, start: float, end: float) -> str:
        with self._lock:
            return self._odometer.source(start, end)

    def odometry_fresh(self, now: float) -> bool:
        with self._lock:
            return self._odometer.odometry_fresh(now)

    def clear(self) -> None:
        with self._lock:
            self._odometer.clear()

    @property
    def rejected(self) -> int:
        return self._odometer.rejected

    @property
    def config(self):
        return self._odometer.config


def run_node(factory: Callable[[], Node], args: list[str] | None = None,
             threads: int = 1) -> None:
    """The ros2/examples main: spin until Ctrl-C or shutdown, then clean up in order.

    threads > 1 spins a MultiThreadedExecutor, for a node whose callback groups must not
    wait on each other (the supervisor's guard and its forwarder). A node refusing its
    start-up parameters logs why and exits with code 2 (a bad value must stop the rover's
    bring-up, not start a node on a setting nobody asked for).
    """
    rclpy.init(args=args)
    node = None
    refused: ParameterError | None = None
    executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else None
    try:
        node = factory()
        if executor is None:
            rclpy.spin(node)
        else:
            executor.add_node(node)
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as error:
        refused = error
        rclpy.logging.get_logger(error.node_name).error(str(error))
    except RCLError:
        if rclpy.ok():
            raise  # a real failure; during shutdown a late timer publish is expected
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if refused is not None:
        sys.exit(PARAMETER_ERROR_EXIT_CODE)
