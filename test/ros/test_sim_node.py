"""The simulator node's own clock: still until start(), frozen by stop(), started once."""

from __future__ import annotations

import time

from conftest import spin_until


def test_the_world_runs_from_start_to_stop_only(ros_context, executor):
    from vineyard_nav.sim.node import SimulatorNode

    simulator = SimulatorNode(context=ros_context, start=False)
    executor.add_node(simulator)
    time.sleep(0.3)
    assert simulator.run_time() == 0.0 and simulator.frames_published == 0
    simulator.start()
    assert spin_until(executor, lambda: simulator.frames_published >= 3, timeout=20.0)
    simulator.stop()
    frames, run_time = simulator.frames_published, simulator.run_time()
    time.sleep(0.3)
    assert simulator.frames_published == frames and simulator.run_time() == run_time
    assert 0.0 < run_time < 20.0
    simulator.start()  # a second start is a no-op, not a restart of finished threads
    time.sleep(0.2)
    assert simulator.frames_published == frames


def quiet_simulator(ros_context, **parameters):
    """A simulator that renders little (1 Hz, no cloud), so the physics thread keeps time."""
    from rclpy.parameter import Parameter

    from vineyard_nav.sim.node import SimulatorNode

    values = {"camera_rate": 1.0, "publish_cloud": False, **parameters}
    return SimulatorNode(context=ros_context, start=False, parameter_overrides=[
        Parameter(name, value=value) for name, value in values.items()])


def test_wheel_odometry_goes_from_odom_to_base_link_at_its_rate(ros_context, executor):
    import math

    import numpy as np
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter

    simulator = quiet_simulator(ros_context)
    listener = rclpy.create_node("odometry_listener", context=ros_context)
    received: list[Odometry] = []
    listener.create_subscription(Odometry, "platform/odom/filtered", received.append, 100)
    executor.add_node(simulator)
    executor.add_node(listener)
    publisher = simulator.odometry_publisher
    assert spin_until(executor, lambda: publisher.get_subscription_count() > 0, timeout=10.0)
    simulator.start()
    assert spin_until(executor, lambda: len(received) >= 10, timeout=10.0)
    first_count, first_time = simulator.odometry_published, time.monotonic()
    spin_until(executor, lambda: False, timeout=1.0)
    rate = (simulator.odometry_published - first_count) / (time.monotonic() - first_time)
    assert 35.0 < rate < 55.0
    message = received[-1]
    assert (message.header.frame_id, message.child_frame_id) == ("odom", "base_link")
    assert message.header.stamp.sec > 0
    covariance = np.reshape(message.pose.covariance, (6, 6))
    assert covariance[0, 0] > 0.0 and covariance[5, 5] > 0.0 and covariance[2, 2] > 1e3
    assert math.isfinite(message.pose.pose.position.x) and message.pose.pose.orientation.w > 0.99

    simulator.set_parameters([Parameter("fault_odometry_nan", value=True)])
    count = len(received)
    assert spin_until(executor, lambda: len(received) >= count + 5, timeout=5.0)
    corrupt = received[-1]
    assert math.isnan(corrupt.pose.pose.position.x) and math.isnan(corrupt.twist.twist.linear.x)
    assert math.isnan(corrupt.pose.pose.orientation.w)

    simulator.set_parameters([Parameter("fault_odometry_lost", value=True)])
    spin_until(executor, lambda: False, timeout=0.3)
    count = len(received)
    spin_until(executor, lambda: False, timeout=0.5)
    assert len(received) == count
    simulator.stop()


def test_spoiled_frames_keep_coming_and_the_cloud_can_be_organised(ros_context, executor):
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Image, PointCloud2

    simulator = quiet_simulator(ros_context, camera_rate=4.0, publish_cloud=True,
                                publish_depth=True, fault_invalid_depth=True)
    listener = rclpy.create_node("camera_listener", context=ros_context)
    clouds: list[PointCloud2] = []
    depths: list[Image] = []
    listener.create_subscription(PointCloud2, "/camera/camera/depth/color/points",
                                 clouds.append, 10)
    listener.create_subscription(Image, "/camera/camera/depth/image_rect_raw", depths.append, 10)
    executor.add_node(simulator)
    executor.add_node(listener)
    assert spin_until(executor, lambda: simulator.cloud_publisher.get_subscription_count() > 0
                      and simulator.depth_publisher.get_subscription_count() > 0, timeout=10.0)
    simulator.start()
    assert spin_until(executor, lambda: len(clouds) >= 2 and len(depths) >= 2, timeout=20.0)
    assert (clouds[-1].height, clouds[-1].width, clouds[-1].point_step) == (1, 0, 20)
    assert (depths[-1].height, depths[-1].width) == (240, 424) and not any(depths[-1].data)

    simulator.set_parameters([Parameter("fault_invalid_depth", value=False),
                              Parameter("organised_cloud", value=True),
                              Parameter("fault_occluded_fraction", value=0.5)])
    count, depth_count = len(clouds), len(depths)
    assert spin_until(executor, lambda: len(clouds) >= count + 2
                      and len(depths) >= depth_count + 2, timeout=20.0)
    cloud = clouds[-1]
    assert (cloud.height, cloud.width, cloud.is_dense) == (240, 424, False)
    depth = depths[-1]
    rows = bytes(depth.data)
    assert any(rows[: len(rows) // 2]) and not any(rows[len(rows) // 2:])
    simulator.stop()


def test_a_lidar_rover_publishes_its_scans_without_being_asked(ros_context, executor):
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import PointCloud2

    from vineyard_nav.sim.node import SimulatorNode
    from vineyard_nav.sim.scenario import Scenario

    scenario = Scenario.from_dict({"sensor": "lidar"})
    simulator = SimulatorNode(scenario, context=ros_context, start=False, parameter_overrides=[
        Parameter("publish_cloud", value=False), Parameter("camera_rate", value=1.0)])
    assert not simulator.parameters.values["publish_lidar"]
    listener = rclpy.create_node("lidar_listener", context=ros_context)
    scans: list[PointCloud2] = []
    listener.create_subscription(PointCloud2, "/velodyne_points", scans.append, 10)
    executor.add_node(simulator)
    executor.add_node(listener)
    assert spin_until(executor, lambda: simulator.lidar_publisher.get_subscription_count() > 0,
                      timeout=10.0)
    simulator.start()
    assert spin_until(executor, lambda: len(scans) >= 3, timeout=10.0)
    first, started = simulator.scans_published, time.monotonic()
    spin_until(executor, lambda: False, timeout=1.5)
    rate = (simulator.scans_published - first) / (time.monotonic() - started)
    assert 6.0 < rate < 11.0
    scan = scans[-1]
    assert (scan.header.frame_id, scan.height, scan.width) == ("velodyne", 16, 1800)
    assert simulator.frames_published == 0
    simulator.set_parameters([Parameter("fault_blackout", value=True)])
    spin_until(executor, lambda: False, timeout=0.3)
    count = len(scans)
    spin_until(executor, lambda: False, timeout=0.5)
    assert len(scans) == count
    simulator.stop()
