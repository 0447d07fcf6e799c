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
