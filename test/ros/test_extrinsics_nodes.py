"""The sensor pose in real nodes: the camera_* parameters where tf2_ros is missing (here),
and tf2's pose, through a stand-in for its Buffer, where it is there (a rover)."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from geometry_msgs.msg import PolygonStamped, TransformStamped
from rcl_interfaces.msg import Log
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from tf_messages import OPTICAL_QUATERNION, quaternion_from_rpy, quaternion_product, transform

from conftest import spin_until
from vineyard_nav.core.transforms import camera_to_base_matrix
from vineyard_nav.nodes.row_detector import RowDetector, row_fitter
from vineyard_nav.nodes.supervisor import SupervisorNode, sensor_to_base
from vineyard_nav.nodes.target_detector import TargetDetectorNode
from vineyard_nav.ros.extrinsics import TF2_AVAILABLE, SensorExtrinsics
from vineyard_nav.ros.messages import make_header, polygon_to_lane, realsense_cloud
from vineyard_nav.ros.node_tools import command_qos

FRAME = "camera_0_depth_optical_frame"
CLOUD_TOPIC = "/camera/camera/depth/color/points"
MOUNT = (0.20, 0.0, 0.45, 0.0, 0.0, 0.0)  # where realistic_row_frame's camera sits


class FrameNotFoundError(Exception):
    """What tf2_ros.LookupException stands for: the frame is not in the tree."""


class StandInBuffer:
    """tf2_ros.Buffer's lookup_transform over a fixed set of TransformStamped (tf2 cannot
    run from the PyPI wheels); a chain from /tf_static comes back stamped at time zero, as
    tf2 stamps it."""

    def __init__(self, *transforms: TransformStamped) -> None:
        self.transforms = {(t.header.frame_id, t.child_frame_id): t for t in transforms}
        self.lookups: list[tuple[str, str]] = []

    def lookup_transform(self, target_frame: str, source_frame: str, time: Time,
                         timeout: Duration = Duration()  # noqa: B008 - tf2's own default
                         ) -> TransformStamped:
        assert isinstance(time, Time) and isinstance(timeout, Duration)
        self.lookups.append((target_frame, source_frame))
        found = self.transforms.get((target_frame, source_frame))
        if found is None:
            raise FrameNotFoundError(f'"{source_frame}" passed to lookupTransform argument '
                                  "source_frame does not exist.")
        return found


def optical_transform(mount=MOUNT, child: str = FRAME) -> TransformStamped:
    x, y, z, roll, pitch, yaw = mount
    return transform("base_link", child, (x, y, z),
                     quaternion_product(quaternion_from_rpy(roll, pitch, yaw),
                                        OPTICAL_QUATERNION))


def rosout_listener(executor, context) -> tuple[Node, list[Log]]:
    node = Node("log_reader", context=context)
    executor.add_node(node)
    received: list[Log] = []
    node.create_subscription(Log, "/rosout", received.append, QoSProfile(
        depth=1000, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    return node, received


def logged(received: list[Log], node: str, text: str) -> bool:
    return any(message.name == node and text in message.msg for message in received)


@pytest.fixture(scope="module")
def row_frame():
    from vineyard_nav.sim.frames import realistic_row_frame

    points, rgb, camera_to_base = realistic_row_frame(424, 240, seed=3)
    np.testing.assert_allclose(camera_to_base, camera_to_base_matrix(*MOUNT), atol=1e-9)
    return points, rgb


def test_the_stand_in_has_the_tf2_buffer_signature():
    # tf2_ros.Buffer.lookup_transform in Jazzy (geometry2 0.36).
    names = list(inspect.signature(StandInBuffer.lookup_transform).parameters)
    assert names == ["self", "target_frame", "source_frame", "time", "timeout"]
    assert inspect.signature(StandInBuffer.lookup_transform).parameters[
        "timeout"].default == Duration()


@pytest.mark.skipif(TF2_AVAILABLE, reason="tf2_ros is installed: the tf2 path is the live one")
def test_without_tf2_the_parameters_place_the_camera_and_it_is_logged(executor, ros_context,
                                                                       row_frame):
    _, log = rosout_listener(executor, ros_context)
    detector = RowDetector(context=ros_context, parameter_overrides=[
        Parameter("camera_x", value=MOUNT[0])])
    executor.add_node(detector)
    assert detector.parameters.values["use_tf"] is True
    assert detector.extrinsics.source == "camera_* parameters"
    (use_tf,) = detector.describe_parameters(["use_tf"])
    assert "/tf_static" in use_tf.description and "camera_*" in use_tf.description

    peer = Node("camera", context=ros_context)
    executor.add_node(peer)
    statuses: list[String] = []
    peer.create_subscription(String, "row/status", statuses.append, command_qos())
    publisher = peer.create_publisher(PointCloud2, CLOUD_TOPIC, 10)
    assert spin_until(executor, lambda: publisher.get_subscription_count() > 0)
    points, rgb = row_frame
    publisher.publish(realsense_cloud(points, rgb, make_header(
        FRAME, peer.get_clock().now().to_msg())))
    assert spin_until(executor, lambda: bool(statuses), timeout=20.0)
    assert statuses[-1].data == "ok"
    assert spin_until(executor, lambda: logged(
        log, "row_detector", f"sensor pose of '{FRAME}' in 'base_link' from camera_* "
        "parameters: x 0.200 y 0.000 z 0.450 m"))
    assert logged(log, "row_detector", "tf2_ros cannot be imported")


def test_tf2_gives_the_pose_caches_tf_static_and_refuses_an_unknown_frame(executor,
                                                                          ros_context):
    _, log = rosout_listener(executor, ros_context)
    node = Node("extrinsics_user", context=ros_context)
    executor.add_node(node)
    mount = (0.31, -0.032, 0.52, 0.0, 0.17, 0.0)
    moving = transform("base_link", "pan_tilt_optical_frame", (0.1, 0.0, 0.8),
                       OPTICAL_QUATERNION)
    moving.header.stamp.sec = 12  # a chain with a /tf link: not cached
    buffer = StandInBuffer(optical_transform(mount), moving)
    values = {"base_frame": "base_link", "use_tf": True, "camera_x": 0.25, "camera_y": 0.0,
              "camera_z": 0.45, "camera_roll": 0.0, "camera_pitch": 0.0, "camera_yaw": 0.0}
    extrinsics = SensorExtrinsics(node, values, buffer=buffer)
    assert extrinsics.source == "tf2"

    expected = camera_to_base_matrix(*mount, optical=True)
    np.testing.assert_allclose(extrinsics.sensor_to_base(FRAME), expected, atol=1e-12)
    np.testing.assert_allclose(extrinsics.sensor_to_base(FRAME), expected, atol=1e-12)
    assert buffer.lookups == [("base_link", FRAME)]  # /tf_static: looked up once
    extrinsics.sensor_to_base("pan_tilt_optical_frame")
    extrinsics.sensor_to_base("pan_tilt_optical_frame")
    assert buffer.lookups.count(("base_link", "pan_tilt_optical_frame")) == 2
    np.testing.assert_allclose(extrinsics.sensor_to_base("base_link"), np.eye(4))

    # Not in the tree: refused, not replaced by the parameters, and said so.
    assert extrinsics.sensor_to_base("camera_1_depth_optical_frame") is None
    assert spin_until(executor, lambda: logged(
        log, "extrinsics_user", "no transform from 'camera_1_depth_optical_frame' to "
        "'base_link' in tf2 (FrameNotFoundError"))
    assert logged(log, "extrinsics_user", f"sensor pose of '{FRAME}' in 'base_link' from "
                  "tf2: x 0.310 y -0.032 z 0.520 m, roll 0.0 pitch 9.7 yaw 0.0 deg")
    # Once the frame is published it is used.
    buffer.transforms[("base_link", "camera_1_depth_optical_frame")] = optical_transform(
        mount, "camera_1_depth_optical_frame")
    np.testing.assert_allclose(extrinsics.sensor_to_base("camera_1_depth_optical_frame"),
                               expected, atol=1e-12)

    # use_tf false: the parameters, whatever tf2 says.
    extrinsics.configure({**values, "use_tf": False})
    assert extrinsics.source == "camera_* parameters"
    np.testing.assert_allclose(extrinsics.sensor_to_base(FRAME),
                               camera_to_base_matrix(0.25, 0, 0.45, 0, 0, 0), atol=1e-12)


def test_the_row_detector_fits_with_tf2_pose_over_wrong_parameters(executor, ros_context,
                                                                    row_frame):
    # The parameters are 30 cm too high and yawed: only tf2's pose gives a row here.
    detector = RowDetector(context=ros_context, parameter_overrides=[
        Parameter("camera_z", value=0.75), Parameter("camera_yaw", value=0.3)])
    executor.add_node(detector)
    buffer = StandInBuffer(optical_transform())
    detector.extrinsics = SensorExtrinsics(detector, detector.parameters.values, buffer)
    peer = Node("camera", context=ros_context)
    executor.add_node(peer)
    statuses: list[String] = []
    lanes: list[PolygonStamped] = []
    peer.create_subscription(String, "row/status", statuses.append, command_qos())
    peer.create_subscription(PolygonStamped, "row/lane", lanes.append, command_qos())
    publisher = peer.create_publisher(PointCloud2, CLOUD_TOPIC, 10)
    assert spin_until(executor, lambda: publisher.get_subscription_count() > 0)
    points, rgb = row_frame

    def publish(frame_id: str) -> None:
        publisher.publish(realsense_cloud(points, rgb, make_header(
            frame_id, peer.get_clock().now().to_msg())))

    publish("camera_1_depth_optical_frame")  # tf2 cannot place it: no row
    assert spin_until(executor, lambda: len(statuses) >= 1, timeout=20.0)
    assert statuses[-1].data == "invalid_input"
    publish(FRAME)
    assert spin_until(executor, lambda: len(statuses) >= 2 and len(lanes) >= 2, timeout=20.0)
    assert statuses[-1].data == "ok"
    np.testing.assert_allclose(detector.body, camera_to_base_matrix(*MOUNT, optical=False),
                               atol=1e-9)
    # The lane is the one the true pose gives, not one 30 cm off and yawed by 0.3 rad.
    true_values = {**detector.parameters.values, "camera_z": MOUNT[2], "camera_yaw": 0.0}
    truth = row_fitter(true_values).fit_camera(points, camera_to_base_matrix(*MOUNT)).lane
    lane = polygon_to_lane(lanes[-1])
    assert lane is not None and truth is not None
    assert abs(lane.middle.angle - truth.middle.angle) < 0.01
    assert abs(lane.middle.y_at(1.0) - truth.middle.y_at(1.0)) < 0.02
    # A parameter change (the supervisor's lane change) keeps tf2's pose.
    (result,) = detector.set_parameters([Parameter("lane_mode", value="left")])
    assert result.successful
    np.testing.assert_allclose(detector.body, camera_to_base_matrix(*MOUNT, optical=False),
                               atol=1e-9)


def test_the_target_detector_and_the_guard_take_tf2_pose(ros_context):
    buffer = StandInBuffer(optical_transform((0.31, 0.05, 0.52, 0.0, 0.0, 0.0)))
    detector = TargetDetectorNode(context=ros_context)
    supervisor = SupervisorNode(context=ros_context)
    try:
        detector.extrinsics = SensorExtrinsics(detector, detector.parameters.values, buffer)
        matrix = detector._sensor_to_base(FRAME)
        np.testing.assert_allclose(matrix[:3, 3], (0.31, 0.05, 0.52))
        assert detector.detector.config.viewpoint == pytest.approx((0.31, 0.05))
        assert detector._sensor_to_base("camera_1_depth_optical_frame") is None

        supervisor.extrinsics = SensorExtrinsics(supervisor, supervisor.parameters.values,
                                                 buffer)
        np.testing.assert_allclose(sensor_to_base(supervisor.extrinsics, FRAME), matrix)
        assert sensor_to_base(supervisor.extrinsics, "camera_1_depth_optical_frame") is None
        np.testing.assert_allclose(sensor_to_base(supervisor.extrinsics, "base_link"),
                                   np.eye(4))
    finally:
        detector.destroy_node()
        supervisor.destroy_node()
