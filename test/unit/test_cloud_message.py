"""A camera cloud read from its CDR bytes, as the nodes' raw subscriptions receive it: the
same points and header as rclpy's deserialisation, and a bad message refused by name."""

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header

from vineyard_nav.core.cloud_codec import decode_cloud
from vineyard_nav.ros.messages import make_header, realsense_cloud
from vineyard_nav.ros.sensor_input import SensorInput, cloud_message


def _camera_cloud(points: int = 500) -> PointCloud2:
    random = np.random.default_rng(7)
    xyz = random.uniform(-2.0, 4.0, (points, 3)).astype(np.float32)
    xyz[::17] = np.nan  # the driver's invalid returns
    rgb = random.integers(0, 255, (points, 3), dtype=np.uint8)
    return realsense_cloud(xyz, rgb, make_header("camera_depth_optical_frame",
                                                 Time(sec=12, nanosec=345)))


@pytest.mark.parametrize("stride", [1, 3])
def test_the_cdr_bytes_decode_to_what_rclpy_deserialises(stride):
    raw = serialize_message(_camera_cloud())
    parsed = cloud_message(raw)
    reference = deserialize_message(raw, PointCloud2)
    ours = decode_cloud(parsed, with_colour=True, stride=stride)
    theirs = decode_cloud(reference, with_colour=True, stride=stride)
    np.testing.assert_array_equal(ours.xyz, theirs.xyz)
    np.testing.assert_array_equal(ours.rgb, theirs.rgb)
    # A real std_msgs/Header: the nodes stamp their own messages with it.
    assert isinstance(parsed.header, Header)
    assert (parsed.header.stamp.sec, parsed.header.stamp.nanosec) == (12, 345)
    assert parsed.header.frame_id == "camera_depth_optical_frame"
    assert make_header("base_link", parsed.header.stamp).stamp.nanosec == 345


def test_a_cloud_of_x_y_z_alone_decodes_to_points_the_consumer_may_change():
    cloud = realsense_cloud(np.ones((4, 3), np.float32), None, Header())
    cloud.fields = cloud.fields[:3]
    cloud.point_step, cloud.row_step = 12, 48
    cloud.data = np.ones((4, 3), np.float32).tobytes()
    points = decode_cloud(cloud_message(serialize_message(cloud))).xyz
    points[0, 0] = 5.0  # a view into the received bytes would refuse this
    assert points.shape == (4, 3)


class _QuietNode:
    def create_subscription(self, *arguments, **options):
        self.raw = options.get("raw")


def test_a_truncated_cloud_is_refused_with_a_reason_and_a_good_one_still_decodes():
    node = _QuietNode()
    frames, rejected = [], []
    sensor = SensorInput(node, {"input": "cloud", "cloud_topic": "points",
                                "qos_reliability": "reliable", "qos_depth": 2},
                         frames.append, lambda header, reason: rejected.append(reason))
    assert node.raw  # the cloud subscription takes CDR bytes
    raw = serialize_message(_camera_cloud())
    sensor._on_cloud(raw[: len(raw) // 2], {})
    assert not frames and rejected and rejected[0].startswith("malformed cloud")
    sensor._on_cloud(raw, {})
    assert len(frames) == 1 and len(frames[0].points) == 500 - len(range(0, 500, 17))
