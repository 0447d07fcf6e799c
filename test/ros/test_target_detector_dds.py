"""target_detector through real DDS: it takes the camera cloud only while the mission needs it.

The supervisor and the target detector run as their own processes (the bring-up's node
graph); this process is the rest of the robot: it switches the supervisor's `mission`
parameter through its parameter service, watches the cloud topic's subscriptions in the ROS
graph, and publishes a synthetic coloured cloud of a vineyard row with a red fruit crate.
With the mission `traverse` the detector has no subscription on the cloud topic at all;
switching to `traverse_and_approach` makes it subscribe and report the crate; switching back
unsubscribes it again.
"""

from __future__ import annotations

import math
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointCloud2

from conftest import spin_until
from target_scenes import CRATE_SIZE, crate_at, scene
from vineyard_nav.core.cloud_codec import structured_view
from vineyard_nav.paths import FASTDDS_PROFILE_VARIABLE, dds_environment
from vineyard_nav.ros.messages import make_header, realsense_cloud
from vineyard_nav.ros.node_tools import command_qos
from vineyard_nav.tools.bringup import NodeGraph

CLOUD_TOPIC = "/camera/camera/depth/color/points"  # the detector's default cloud_topic
CRATE = (3.0, -0.75)  # base_link [m]; the crate stands on the ground, 0.3 m high
PAUSED = "mission traverse: detection paused"
ACTIVE = "mission traverse_and_approach: detection on"


class Robot:
    """The test's side of the graph: mission switch, cloud publisher, detection listener."""

    def __init__(self, executor, context, log_directory: Path) -> None:
        self.executor = executor
        self.log = log_directory / "target_detector.log"
        self.node = Node("robot_peer", context=context)
        executor.add_node(self.node)
        self.cloud = self.node.create_publisher(PointCloud2, CLOUD_TOPIC, 2)
        self.detections: list[PointCloud2] = []
        self.points: list[PointStamped] = []
        self.node.create_subscription(PointCloud2, "targets/detections",
                                      self.detections.append, command_qos())
        self.node.create_subscription(PointStamped, "targets/point", self.points.append,
                                      command_qos())
        self.parameters = self.node.create_client(SetParameters, "/supervisor/set_parameters")

    def cloud_subscribers(self) -> list[str]:
        return [info.node_name for info in self.node.get_subscriptions_info_by_topic(
            CLOUD_TOPIC)]

    def detector_log(self) -> str:
        return self.log.read_text() if self.log.is_file() else ""

    def wait(self, predicate, timeout: float) -> bool:
        return spin_until(self.executor, predicate, timeout=timeout)

    def set_mission(self, mission: str) -> None:
        assert self.parameters.wait_for_service(timeout_sec=20.0), "no supervisor parameters"
        request = SetParameters.Request(
            parameters=[Parameter("mission", value=mission).to_parameter_msg()])
        future = self.parameters.call_async(request)
        assert self.wait(future.done, timeout=10.0), f"setting mission {mission} timed out"
        assert future.result().results[0].successful, future.result().results[0].reason

    def publish_crate_cloud(self, rng: np.random.Generator) -> None:
        points, colours = scene(rng, [crate_at(*CRATE)])
        header = make_header("base_link", self.node.get_clock().now().to_msg())
        self.cloud.publish(realsense_cloud(points, colours, header))


@pytest.fixture
def robot(executor, ros_context, ros_domain, tmp_path):
    environment = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain),
                   "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "OMP_NUM_THREADS": "1"}
    # The supervisor's collision guard reads a camera of its own here, so that the only
    # subscriber of CLOUD_TOPIC to count is the detector's.
    graph = NodeGraph(nodes=("supervisor", "target_detector"), respawn=False,
                      log_directory=tmp_path / "logs", environment=environment,
                      extra_arguments={"supervisor": ["-p", "cloud_topic:=guard_camera"]})
    graph.start()
    try:
        yield Robot(executor, ros_context, tmp_path / "logs")
    finally:
        graph.stop()


def test_the_detector_subscribes_to_the_cloud_only_while_the_mission_wants_targets(robot):
    rng = np.random.default_rng(5)
    # Both processes are up and the detector got the supervisor's latched mission.
    assert robot.wait(lambda: robot.node.get_subscriptions_info_by_topic(
        "/supervisor/mission") and robot.node.count_publishers("/supervisor/mission"), 30.0)
    assert robot.wait(lambda: PAUSED in robot.detector_log(), 20.0), robot.detector_log()

    # Plain traversal: nobody takes the camera cloud, and a crate in view is not reported.
    assert robot.cloud_subscribers() == [] and robot.cloud.get_subscription_count() == 0
    robot.publish_crate_cloud(rng)
    robot.wait(lambda: False, timeout=1.5)
    assert robot.cloud_subscribers() == [] and robot.cloud.get_subscription_count() == 0
    assert robot.detections == [] and robot.points == []

    # Traverse and approach targets: the detector subscribes and finds the crate.
    robot.set_mission("traverse_and_approach")
    assert robot.wait(lambda: robot.cloud.get_subscription_count() == 1, 15.0), (
        robot.cloud_subscribers(), robot.detector_log())
    # The endpoint can be discovered a moment before the node that owns it is named.
    assert robot.wait(lambda: robot.cloud_subscribers() == ["target_detector"], 5.0), (
        robot.cloud_subscribers())
    assert ACTIVE in robot.detector_log()
    deadline = time.monotonic() + 30.0
    while not robot.points and time.monotonic() < deadline:  # a frame may meet a busy node
        robot.publish_crate_cloud(rng)
        robot.wait(lambda: bool(robot.points), timeout=1.0)
    assert robot.points, (len(robot.detections), robot.detector_log())
    found = [structured_view(message).reshape(-1) for message in robot.detections]
    found = [rows for rows in found if len(rows)]
    assert found, "detections published, but every one empty"
    for rows in found:
        assert len(rows) == 1, rows  # one crate, one detection
        crate = rows[0]
        error = math.dist((crate["x"], crate["y"], crate["z"]), (*CRATE, 0.15))
        assert error < 0.1, crate
        assert 0.2 < crate["confidence"] <= 1.0, crate
        size = (crate["size_x"], crate["size_y"], crate["size_z"])
        assert np.allclose(size, CRATE_SIZE, atol=0.15), crate
    best = robot.points[-1]
    assert best.header.frame_id == "base_link"
    assert math.dist((best.point.x, best.point.y), CRATE) < 0.1, best

    # Back to plain traversal: the subscription is gone from the graph.
    robot.set_mission("traverse")
    assert robot.wait(lambda: robot.cloud.get_subscription_count() == 0
                      and not robot.cloud_subscribers(), 15.0), robot.cloud_subscribers()
    assert robot.wait(lambda: robot.detector_log().count(PAUSED) == 2, 5.0), (
        robot.detector_log())
    detected = len(robot.detections)
    robot.publish_crate_cloud(rng)
    robot.wait(lambda: False, timeout=1.5)
    assert len(robot.detections) == detected
    log = robot.detector_log()
    assert not re.search(r"Traceback|\bERROR\b", log), log


def test_the_graph_runs_the_detector_below_the_steering_loop_with_shared_memory(ros_domain,
                                                                               tmp_path):
    """NodeGraph's children: the detector at niceness +5, every node with our Fast DDS
    profile (8 MB shared-memory segments, so a 2 MB cloud does not fall back to UDP)."""
    environment = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain),
                   "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "OMP_NUM_THREADS": "1"}
    environment.pop(FASTDDS_PROFILE_VARIABLE, None)
    graph = NodeGraph(nodes=("supervisor", "target_detector"), respawn=False,
                      log_directory=tmp_path / "logs", environment=environment)
    graph.start()
    try:
        base = os.getpriority(os.PRIO_PROCESS, 0)
        detector, supervisor = graph.pid("target_detector"), graph.pid("supervisor")
        assert os.getpriority(os.PRIO_PROCESS, detector) == min(base + 5, 19)
        assert os.getpriority(os.PRIO_PROCESS, supervisor) == base
        for pid in (detector, supervisor):
            variables = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
            profiles = [v for v in variables if v.startswith(FASTDDS_PROFILE_VARIABLE.encode())]
            assert len(profiles) == 1 and profiles[0].endswith(b"/fastdds_large_clouds.xml")
    finally:
        graph.stop()


def test_a_profile_the_user_chose_is_kept():
    chosen = {FASTDDS_PROFILE_VARIABLE: "/opt/robot/fastdds.xml", "PATH": "/usr/bin"}
    assert dds_environment(chosen) == chosen
    ours = dds_environment({"PATH": "/usr/bin"})[FASTDDS_PROFILE_VARIABLE]
    assert Path(ours).is_file() and Path(ours).name == "fastdds_large_clouds.xml"
