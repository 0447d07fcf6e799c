"""Row detector, NMPC and fallback nodes through real DDS, fed like a rover feeds them."""

import array
import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PolygonStamped, TwistStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2, PointField, TimeReference
from std_msgs.msg import Bool, String

from conftest import REPOSITORY, spin_until
from vineyard_nav.core.geometry import Lane, Line
from vineyard_nav.nodes.fallback_controller import FallbackControllerNode
from vineyard_nav.nodes.nmpc_controller import NmpcControllerNode
from vineyard_nav.nodes.row_detector import RowDetector
from vineyard_nav.nodes.target_approach import TargetApproachNode
from vineyard_nav.ros.messages import (
    lane_to_polygon,
    make_header,
    points_to_cloud,
    polygon_to_lane,
    realsense_cloud,
)
from vineyard_nav.ros.node_tools import command_qos, stamp_nanoseconds

CAMERA = {"camera_x": 0.20, "camera_y": 0.0, "camera_z": 0.45, "camera_pitch": 0.0}


@pytest.fixture(scope="module")
def row_frame():
    from vineyard_nav.sim.frames import realistic_row_frame

    points, rgb, _camera_to_base = realistic_row_frame(424, 240, seed=3)
    return points, rgb


class Peer:
    """The rest of the graph: records what the node under test publishes."""

    def __init__(self, executor, context):
        self.node = Node("peer", context=context)
        executor.add_node(self.node)
        self.executor = executor
        self.received: dict[str, list] = {}

    def listen(self, kind, topic):
        self.received[topic] = []
        self.node.create_subscription(kind, topic, self.received[topic].append, command_qos())

    def publisher(self, kind, topic):
        return self.node.create_publisher(kind, topic, command_qos())

    def wait(self, topic, count=1, timeout=15.0):
        return spin_until(self.executor, lambda: len(self.received[topic]) >= count, timeout)


def test_row_detector_turns_a_camera_cloud_into_lane_borders(executor, ros_context, row_frame):
    points, rgb = row_frame
    detector = RowDetector(context=ros_context, parameter_overrides=[
        Parameter(name, value=value) for name, value in CAMERA.items()])
    executor.add_node(detector)
    peer = Peer(executor, ros_context)
    for topic, kind in (("row/lane", PolygonStamped), ("row/borders", PolygonStamped),
                        ("row/obstacles", PointCloud2), ("row/status", String),
                        ("row/frame_arrival", TimeReference)):
        peer.listen(kind, topic)
    cloud_publisher = peer.node.create_publisher(PointCloud2, "/camera/camera/depth/color/points",
                                                 10)
    assert spin_until(executor, lambda: cloud_publisher.get_subscription_count() > 0)
    header = make_header("camera_depth_optical_frame", peer.node.get_clock().now().to_msg())
    cloud = realsense_cloud(points, rgb, header)
    before = peer.node.get_clock().now().nanoseconds
    cloud_publisher.publish(cloud)
    assert peer.wait("row/lane") and peer.wait("row/status") and peer.wait("row/obstacles")
    assert peer.wait("row/frame_arrival")
    # The frame's publication (its DDS source timestamp), keyed by the frame's stamp.
    arrival = peer.received["row/frame_arrival"][-1]
    assert arrival.time_ref == header.stamp
    published = stamp_nanoseconds(arrival.header.stamp)
    assert before <= published <= peer.node.get_clock().now().nanoseconds
    assert peer.received["row/status"][-1].data == "ok"
    borders = polygon_to_lane(peer.received["row/borders"][-1])
    lane = polygon_to_lane(peer.received["row/lane"][-1])
    # The default world: plant rows 1.5 m apart on both sides of a centred rover; the
    # canopy's inner face is a little inside the trunk line.
    assert 0.35 < borders.left.intercept < 0.75 and -0.75 < borders.right.intercept < -0.35
    assert abs(math.degrees(borders.left.angle)) < 3 and abs(math.degrees(
        borders.right.angle)) < 3
    assert lane.width_at(0.0) == pytest.approx(borders.width_at(0.0) - 0.6, abs=0.02)
    assert peer.received["row/lane"][-1].header.stamp == header.stamp
    assert peer.received["row/lane"][-1].header.frame_id == "base_link"


def test_row_detector_survives_bad_clouds_and_says_no_row(executor, ros_context, row_frame):
    detector = RowDetector(context=ros_context, parameter_overrides=[
        Parameter("camera_frame", value="camera_depth_optical_frame")])
    executor.add_node(detector)
    peer = Peer(executor, ros_context)
    peer.listen(String, "row/status")
    peer.listen(PolygonStamped, "row/lane")
    publisher = peer.node.create_publisher(PointCloud2, "/camera/camera/depth/color/points", 10)
    assert spin_until(executor, lambda: publisher.get_subscription_count() > 0)
    clock = peer.node.get_clock()

    def header(frame="camera_depth_optical_frame"):
        return make_header(frame, clock.now().to_msg())

    bad = PointCloud2(header=header(), height=1, width=10, point_step=12, row_step=120)
    bad.fields = [PointField(name="x", offset=0, datatype=7, count=1)]  # no y, z
    bad.data = array.array("B", bytes(120))
    short = points_to_cloud(np.ones((5, 3), np.float32), header())
    short.data = short.data[:-4]
    wrong_frame = points_to_cloud(np.ones((5, 3), np.float32), header("somewhere_else"))
    nan_cloud = points_to_cloud(np.full((50, 3), np.nan, np.float32), header())
    empty = points_to_cloud(np.zeros((0, 3), np.float32), header())
    stale = points_to_cloud(np.ones((5, 3), np.float32), header())
    stale.header.stamp.sec -= 60
    for message in (bad, short, wrong_frame, nan_cloud, empty, stale):
        publisher.publish(message)
        spin_until(executor, lambda: False, timeout=0.1)
    assert peer.wait("row/status", 6)
    statuses = [m.data for m in peer.received["row/status"]]
    # An all-NaN or empty cloud is a sensor that cannot see: blind, not an empty row end.
    assert statuses.count("invalid_input") == 4 and statuses.count("blind") == 2
    assert all(len(m.polygon.points) == 0 for m in peer.received["row/lane"])
    rejected = detector.set_parameters([Parameter("voxel_size", value=-1.0)])
    assert not rejected[0].successful and "voxel_size" in rejected[0].reason
    # Still alive and working after all that.
    points, rgb = row_frame
    publisher.publish(realsense_cloud(points, rgb, header()))
    assert spin_until(executor, lambda: peer.received["row/status"][-1].data == "ok")


def _publish_row(peer, publishers, lane: Lane | None, borders: Lane | None, obstacles):
    header = make_header("base_link", peer.node.get_clock().now().to_msg())
    publishers["obstacles"].publish(points_to_cloud(obstacles, header))
    publishers["borders"].publish(lane_to_polygon(borders, header))
    publishers["lane"].publish(lane_to_polygon(lane, header))
    return header


def test_nmpc_node_bounded_command_at_its_control_rate_and_zero_when_stale(executor,
                                                                          ros_context):
    controller = NmpcControllerNode(context=ros_context, parameter_overrides=[
        Parameter("max_linear_speed", value=0.4), Parameter("lane_timeout", value=0.4),
        Parameter("control_rate", value=10.0)])
    executor.add_node(controller)
    peer = Peer(executor, ros_context)
    peer.listen(TwistStamped, "nmpc/cmd_vel")
    publishers = {part: peer.publisher(kind, f"row/{part}") for part, kind in (
        ("lane", PolygonStamped), ("borders", PolygonStamped), ("obstacles", PointCloud2))}
    assert spin_until(executor, lambda: publishers["lane"].get_subscription_count() > 0)
    borders = Lane(Line(0.0, 0.9), Line(0.0, -0.9))
    lane = Lane(Line(0.0, 0.6), Line(0.0, -0.6))
    commands = peer.received["nmpc/cmd_vel"]
    # A 30 Hz camera into a 10 Hz control rate: a command for about every third frame,
    # each stamped with the frame it answers, in order (solving every frame gave 30).
    stamps = []
    started = time.monotonic()
    for _ in range(30):
        stamps.append(_publish_row(peer, publishers, lane, borders,
                                   np.zeros((0, 3), np.float32)).stamp)
        spin_until(executor, lambda: False, timeout=1 / 30)
    spin_until(executor, lambda: False, timeout=0.1)
    elapsed = time.monotonic() - started
    answered = [c for c in commands if c.header.stamp in stamps]
    assert 5 <= len(answered) <= 10.0 * elapsed + 2
    order = [stamps.index(c.header.stamp) for c in answered]
    assert order == sorted(set(order))
    assert all(0.0 <= c.twist.linear.x <= 0.4 and abs(c.twist.angular.z) <= 0.5
               for c in answered)
    assert answered[-1].twist.linear.x > 0.2  # a clear lane: drive on
    # A lane with NaN is malformed: zero, and the node keeps going.
    bad = lane_to_polygon(lane, make_header("base_link", peer.node.get_clock().now().to_msg()))
    bad.polygon.points[0].y = float("nan")
    header = bad.header
    publishers["obstacles"].publish(points_to_cloud(np.zeros((0, 3), np.float32), header))
    publishers["borders"].publish(lane_to_polygon(borders, header))
    publishers["lane"].publish(bad)
    assert spin_until(executor, lambda: any(c.header.stamp == header.stamp for c in commands))
    assert next(c for c in commands if c.header.stamp == header.stamp).twist.linear.x == 0.0
    # No more row estimates: zero within the timeout and a little.
    spin_until(executor, lambda: False, timeout=0.7)
    assert commands[-1].twist.linear.x == 0.0 and commands[-1].twist.angular.z == 0.0


def test_fallback_node_turns_toward_the_last_trusted_row(executor, ros_context):
    fallback = FallbackControllerNode(context=ros_context)
    executor.add_node(fallback)
    peer = Peer(executor, ros_context)
    peer.listen(TwistStamped, "fallback/cmd_vel")
    peer.listen(Bool, "fallback/aligned")
    status = peer.publisher(String, "row/status")
    borders = peer.publisher(PolygonStamped, "row/borders")
    assert spin_until(executor, lambda: borders.get_subscription_count() > 0)
    tilted = Lane(Line(math.tan(0.4), 0.8), Line(math.tan(0.4), -0.8))  # row 0.4 rad left
    for _ in range(3):
        status.publish(String(data="ok"))
        spin_until(executor, lambda: False, timeout=0.05)
        borders.publish(lane_to_polygon(tilted, make_header("base_link")))
        spin_until(executor, lambda: False, timeout=0.05)
    assert peer.wait("fallback/cmd_vel", 3)
    last = peer.received["fallback/cmd_vel"][-1].twist
    assert last.angular.z == pytest.approx(0.4, abs=0.05) and last.linear.x == 0.0
    assert not peer.received["fallback/aligned"][-1].data
    # A one-sided fit on 1.9 m of row, 1 rad off that (a line through a gap to the next
    # row): the row cannot turn so far, the fallback keeps turning toward the trusted row.
    through_gap = Lane(Line(math.tan(-0.6), 0.8), Line(math.tan(-0.6), -0.8))
    status.publish(String(data="one_side_missing"))
    spin_until(executor, lambda: False, timeout=0.05)
    borders.publish(lane_to_polygon(through_gap, make_header("base_link"), 1.0, 2.9))
    spin_until(executor, lambda: False, timeout=0.3)
    last = peer.received["fallback/cmd_vel"][-1].twist
    assert last.angular.z == pytest.approx(0.4, abs=0.05)


def test_target_approach_node_plans_with_the_footprint_of_the_robot_file(executor, ros_context):
    """config/husky.yaml as the node reads it: valid as a whole (no fall-back to the Jackal
    defaults), and the approach's own NMPC keeps the Husky's three circles."""
    node = TargetApproachNode(context=ros_context, cli_args=[
        "--ros-args", "--params-file", str(REPOSITORY / "config" / "husky.yaml")])
    executor.add_node(node)
    approach = node.approach
    assert (approach.config.rover_length, approach.config.rover_width) == (0.99, 0.67)
    assert approach.config.stand_off == 0.8 and approach.config.safety_margin == 0.4
    planner = approach.planner.config
    assert (planner.footprint_circles, planner.footprint_length) == (3, 0.99)
    assert planner.obstacle_clearance == 0.40 and planner.safety_margin == 0.4


@pytest.fixture(scope="module")
def simulated_frame():
    """One 424x240 capture of the default row, with its depth image, as the recorder takes it."""
    from vineyard_nav.paths import scenario_file
    from vineyard_nav.sim.scenario import Scenario
    from vineyard_nav.sim.simulation import Simulation

    simulation = Simulation.from_scenario(Scenario.from_yaml(scenario_file("straight_1p5")))
    return simulation.capture(with_images=True)


def test_row_detector_reads_compressed_depth_with_its_camera_info(executor, ros_context,
                                                                 simulated_frame):
    from sensor_msgs.msg import CameraInfo, CompressedImage

    from vineyard_nav.tools.bags.camera_messages import compressed_depth_messages

    detector = RowDetector(context=ros_context, parameter_overrides=[
        Parameter("input", value="compressed_depth"),
        *(Parameter(name, value=value) for name, value in CAMERA.items())])
    executor.add_node(detector)
    assert detector.sensor.topic == "/camera/camera/depth/image_rect_raw/compressedDepth"
    peer = Peer(executor, ros_context)
    peer.listen(String, "row/status")
    peer.listen(PolygonStamped, "row/borders")
    image_publisher = peer.node.create_publisher(CompressedImage, detector.sensor.topic, 10)
    info_publisher = peer.node.create_publisher(CameraInfo, "/camera/camera/depth/camera_info",
                                                10)
    assert spin_until(executor, lambda: image_publisher.get_subscription_count() > 0
                      and info_publisher.get_subscription_count() > 0)

    def publish(format_text=None):
        image, info = compressed_depth_messages(simulated_frame,
                                                peer.node.get_clock().now().nanoseconds)
        if format_text is not None:
            image.format = format_text
        info_publisher.publish(info)
        spin_until(executor, lambda: detector.sensor.projector is not None, timeout=2.0)
        image_publisher.publish(image)

    publish()
    assert peer.wait("row/status") and peer.wait("row/borders")
    assert peer.received["row/status"][-1].data == "ok"
    borders = polygon_to_lane(peer.received["row/borders"][-1])
    assert 0.35 < borders.left.intercept < 0.75 and -0.75 < borders.right.intercept < -0.35
    publish("16UC1; compressedDepth rvl")  # PNG bytes read as RVL: refused, the node carries on
    assert spin_until(executor,
                      lambda: peer.received["row/status"][-1].data == "invalid_input")
    publish()
    assert spin_until(executor, lambda: peer.received["row/status"][-1].data == "ok")
    assert detector.rejected == 1


class _QuietNode:
    """Just what SensorInput asks of a node, to call its callbacks without DDS."""

    def create_subscription(self, *arguments, **options):
        return None


def test_sensor_input_drops_the_origin_points_of_an_ordered_cloud(simulated_frame):
    from vineyard_nav.ros.sensor_input import SensorInput
    from vineyard_nav.tools.bags.camera_messages import ordered_cloud

    frames, rejected = [], []
    sensor = SensorInput(_QuietNode(), {"input": "cloud", "cloud_topic": "points",
                                        "qos_reliability": "reliable", "qos_depth": 5},
                         frames.append, lambda header, reason: rejected.append(reason),
                         colour=True)
    cloud = ordered_cloud(simulated_frame, 10**18)
    records = np.frombuffer(bytes(cloud.data), "<f4").reshape(-1, 5).copy()
    records[np.isnan(records[:, 0]), :3] = 0.0  # no depth as (0, 0, 0), not NaN
    cloud.data = array.array("B", records.tobytes())
    sensor._on_cloud(cloud, {})
    assert not rejected
    frame = frames[-1]
    assert frame.pixels == 424 * 240
    assert len(frame.points) == len(simulated_frame.points) < frame.pixels
    assert not (frame.points == 0).all(axis=1).any()
    assert len(frame.colours) == len(frame.points)
    with pytest.raises(ValueError, match="input must be one of"):
        SensorInput(_QuietNode(), {"input": "colour", "qos_reliability": "reliable",
                                   "qos_depth": 5}, frames.append, print)


def test_row_detector_remembers_a_width_only_in_a_row(executor, ros_context, row_frame):
    """supervisor/progress's phase reaches the fitter over DDS (latched, as the supervisor
    publishes it): a headland turn forgets the width, and a message not understood is
    logged and changes nothing."""
    from vineyard_nav.nodes.row_detector import progress_in_row
    from vineyard_nav.ros.node_tools import latched_qos

    assert progress_in_row('{"row_index": 1, "phase": "in_row"}') is True
    assert progress_in_row('{"row_index": 1, "phase": "turning"}') is False
    for bad in ("", "not json", "[1, 2]", '{"row_index": 1}', '{"phase": 3}'):
        assert progress_in_row(bad) is None
    points, rgb = row_frame
    detector = RowDetector(context=ros_context, parameter_overrides=[
        Parameter(name, value=value) for name, value in CAMERA.items()])
    executor.add_node(detector)
    peer = Peer(executor, ros_context)
    peer.listen(String, "row/status")
    cloud_publisher = peer.node.create_publisher(PointCloud2, "/camera/camera/depth/color/points",
                                                 10)
    progress = peer.node.create_publisher(String, "supervisor/progress", latched_qos())
    assert spin_until(executor, lambda: cloud_publisher.get_subscription_count() > 0)
    header = make_header("camera_depth_optical_frame", peer.node.get_clock().now().to_msg())
    cloud_publisher.publish(realsense_cloud(points, rgb, header))
    assert peer.wait("row/status") and peer.received["row/status"][-1].data == "ok"
    assert detector.fitter.last_row_width is not None
    progress.publish(String(data='{"row_index": 0, "phase": "turning"}'))
    assert spin_until(executor, lambda: not detector.fitter.in_row)
    assert detector.fitter.last_row_width is None
    progress.publish(String(data="garbage"))
    progress.publish(String(data='{"row_index": 1, "phase": "in_row"}'))
    assert spin_until(executor, lambda: detector.fitter.in_row)
    header = make_header("camera_depth_optical_frame", peer.node.get_clock().now().to_msg())
    cloud_publisher.publish(realsense_cloud(points, rgb, header))
    assert peer.wait("row/status", count=2)
    assert detector.fitter.last_row_width is not None
