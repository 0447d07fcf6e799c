"""Recording the simulator into bags, and reading bags back: topics, layouts, tf, truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import REPOSITORY
from vineyard_nav.core.cloud_codec import decode_cloud
from vineyard_nav.core.compressed_depth import decode_compressed_depth
from vineyard_nav.core.transforms import camera_to_base_matrix, rotation_from_quaternion
from vineyard_nav.tools.bags.bag_io import (
    InputError,
    chain_to_base,
    find_camera_source,
    open_bag,
    static_transforms,
    storage_of,
    topic_summaries,
)
from vineyard_nav.tools.bags.field_recording import field_topics, ros2_bag_record_command
from vineyard_nav.tools.bags.record import RecordOptions, quaternion_from_rotation, record

BAGS = REPOSITORY / "bags"
SAMPLES = {
    "straight_cloud_mcap": ("mcap", "cloud", "realsense"),
    "misaligned_depth_db3": ("sqlite3", "depth", "16UC1"),
    "gappy_velodyne_mcap": ("mcap", "cloud", "velodyne"),
    "compressed_depth_mcap": ("mcap", "compressed_depth", "16UC1; compressedDepth png"),
    "ordered_cloud_mcap": ("mcap", "cloud", "realsense"),
    "aligned_depth_mcap": ("mcap", "depth", "16UC1"),
}
# The bags added with the compressedDepth, ordered-cloud and aligned-depth readers.
SMALL_SAMPLES = ("compressed_depth_mcap", "ordered_cloud_mcap", "aligned_depth_mcap")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """Every stream at once, in sqlite3, tiny: the recorder's whole output in one bag."""
    path = tmp_path_factory.mktemp("record") / "all_streams"
    record(RecordOptions(frames=4, output=path, storage="sqlite3",
                         streams=("cloud", "depth", "lidar"), resolution=(106, 60)))
    return path


def test_sample_bags_are_small_cover_both_formats_and_have_truth_and_a_recipe():
    readme = (BAGS / "README.md").read_text()
    total = 0
    for name, (storage, _, _) in SAMPLES.items():
        directory = BAGS / name
        assert storage_of(directory) == storage
        assert (directory / "ground_truth.json").is_file()
        assert f"--output bags/{name}" in readme
        size = sum(item.stat().st_size for item in directory.iterdir())
        if name in SMALL_SAMPLES:
            assert size < 1.5e6, name
        total += size
    assert total < 11e6


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_sample_bag_camera_source_is_found_by_type(name):
    _, kind, layout = SAMPLES[name]
    with open_bag(BAGS / name) as reader:
        source = find_camera_source(reader)
    assert (source.kind, source.layout) == (kind, layout)


def test_recorded_bag_has_every_stream_tf_commands_and_truth(recorded):
    with open_bag(recorded) as reader:
        counts = {item.name: item.count for item in topic_summaries(reader)}
        # The camera cloud is preferred over the depth image and the lidar.
        assert find_camera_source(reader).topic == "/camera/camera/depth/color/points"
        lidar = find_camera_source(reader, "/velodyne_points")
        transforms = static_transforms(reader)
        connection = reader.topics["/velodyne_points"].connections
        _, _, raw = next(reader.messages(connections=connection))
        scan = reader.deserialize(raw, "sensor_msgs/msg/PointCloud2")
    assert counts["/camera/camera/depth/color/points"] == 4
    assert counts["/camera/camera/depth/image_rect_raw"] == 4
    assert counts["/camera/camera/depth/camera_info"] == 4
    assert counts["/cmd_vel"] == counts["/sim/ground_truth"] == 4
    assert counts["/velodyne_points"] == 2  # 10 Hz next to a 30 Hz camera
    assert counts["/tf_static"] == 1
    assert lidar.layout == "velodyne"
    assert (scan.height, scan.point_step) == (16, 22)
    assert [f.name for f in scan.fields] == ["x", "y", "z", "intensity", "ring", "time"]
    assert len(decode_cloud(scan).xyz) > 1000
    truth = json.loads((recorded / "ground_truth.json").read_text())
    mount = truth["camera_mount"]
    expected = camera_to_base_matrix(*(mount[k] for k in ("x", "y", "z", "roll", "pitch",
                                                          "yaw")), optical=True)
    chained = chain_to_base(transforms, "base_link", "camera_depth_optical_frame")
    np.testing.assert_allclose(chained, expected, atol=1e-9)
    assert chain_to_base(transforms, "base_link", "no_such_frame") is None
    assert truth["scenario"] == "straight_1p5" and truth["seed"] == 1
    assert len(truth["frames"]) == 4
    first = truth["frames"][0]
    # Centred in a 1.5 m row: inner borders symmetric, inside the plant-row lines.
    assert first["left_border"]["intercept"] == pytest.approx(
        -first["right_border"]["intercept"], abs=1e-6)
    assert 0.4 < first["left_border"]["intercept"] < first["left_row_line"]["intercept"] == (
        pytest.approx(0.75, abs=1e-6))


def test_recorder_refuses_to_overwrite_without_asking(recorded):
    with pytest.raises(InputError, match="exists"):
        record(RecordOptions(frames=1, output=recorded))


@pytest.mark.parametrize("angles", [(0.0, 0.0, 0.0), (0.3, -0.2, 2.9), (math.pi, 0.0, 0.0),
                                    (0.0, math.pi / 2 - 1e-3, -math.pi / 2), (0, 0, math.pi)])
def test_quaternion_round_trip(angles):
    rotation = camera_to_base_matrix(0, 0, 0, *angles, optical=True)[:3, :3]
    x, y, z, w = quaternion_from_rotation(rotation)
    assert math.isclose(x * x + y * y + z * z + w * w, 1.0, rel_tol=1e-9)
    np.testing.assert_allclose(rotation_from_quaternion(x, y, z, w), rotation, atol=1e-9)


def _first(reader, topic: str):
    connections = reader.topics[topic].connections
    connection, _, raw = next(reader.messages(connections=connections))
    return reader.deserialize(raw, connection.msgtype)


def test_compressed_depth_sample_holds_what_image_transport_publishes():
    with open_bag(BAGS / "compressed_depth_mcap") as reader:
        source = find_camera_source(reader)
        image = _first(reader, source.topic)
        info = _first(reader, source.info_topic)
        topics = set(reader.topics)
    assert source.topic == "/camera/camera/depth/image_rect_raw/compressedDepth"
    assert source.info_topic == "/camera/camera/depth/camera_info"
    assert {"/tf_static", "/platform/odom/filtered", "/cmd_vel"} <= topics
    assert image.format == "16UC1; compressedDepth png"
    assert bytes(image.data[12:16]) == b"\x89PNG"
    depth, _ = decode_compressed_depth(image)
    assert depth.shape == (info.height, info.width) == (240, 424)
    assert 0.3 < np.median(depth[depth > 0]) < 10.0


def test_ordered_cloud_sample_is_organised_with_nan_for_no_depth():
    with open_bag(BAGS / "ordered_cloud_mcap") as reader:
        cloud = _first(reader, find_camera_source(reader).topic)
    assert (cloud.height, cloud.width, cloud.point_step) == (90, 160, 20)
    assert not cloud.is_dense
    decoded = decode_cloud(cloud)
    missing = decoded.total_points - len(decoded.xyz)
    assert decoded.organised and decoded.total_points == 160 * 90
    assert 0 < missing < decoded.total_points  # sky and far ground have no depth


def test_aligned_depth_sample_pairs_the_image_with_its_own_camera_info():
    with open_bag(BAGS / "aligned_depth_mcap") as reader:
        source = find_camera_source(reader)
        transforms = static_transforms(reader)
    assert source.topic == "/camera/camera/aligned_depth_to_color/image_raw"
    assert source.info_topic == "/camera/camera/aligned_depth_to_color/camera_info"
    assert source.frame_id == "camera_color_optical_frame"
    assert chain_to_base(transforms, "base_link", "camera_color_optical_frame") is not None


@pytest.fixture(scope="module")
def recorded_compressed(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("record") / "compressed_32"
    record(RecordOptions(frames=2, output=path, streams=("compressed_depth",),
                         compressed_encoding="32FC1", resolution=(106, 60)))
    return path


def test_compressed_depth_is_found_when_it_is_the_only_depth(recorded_compressed):
    with open_bag(recorded_compressed) as reader:
        source = find_camera_source(reader)
        image = _first(reader, source.topic)
    assert source.kind == "compressed_depth" and image.format.startswith("32FC1")
    depth, _ = decode_compressed_depth(image)
    assert np.isnan(depth).any() and np.nanmax(depth) < 10.0


def test_raw_depth_is_preferred_over_its_compressed_copy(tmp_path):
    path = tmp_path / "both"
    record(RecordOptions(frames=1, output=path, streams=("depth", "compressed_depth"),
                         resolution=(106, 60)))
    with open_bag(path) as reader:
        assert find_camera_source(reader).kind == "depth"
        given = find_camera_source(reader, "/camera/camera/depth/image_rect_raw/compressedDepth")
    assert given.kind == "compressed_depth"
    assert given.info_topic == "/camera/camera/depth/camera_info"


def test_recorder_refuses_two_layouts_on_one_cloud_topic(tmp_path):
    with pytest.raises(InputError, match="one topic"):
        record(RecordOptions(frames=1, output=tmp_path / "x",
                             streams=("cloud", "ordered_cloud")))


def test_field_recording_line_is_the_one_documented():
    readme = (BAGS / "README.md").read_text()
    assert ros2_bag_record_command() in readme
    assert field_topics() == ("/camera/camera/depth/image_rect_raw/compressedDepth",
                              "/camera/camera/depth/camera_info", "/tf_static",
                              "/platform/odom/filtered", "/cmd_vel")
    for camera in ("depth", "aligned_depth", "cloud"):
        assert " ".join(field_topics(camera)[:-3]) in readme
    with pytest.raises(ValueError, match="camera stream"):
        field_topics("colour")


def test_a_colour_compressed_image_is_no_depth_source(tmp_path):
    from sensor_msgs.msg import CameraInfo, CompressedImage

    from vineyard_nav.tools.bags.bag_io import BagWriter

    path = tmp_path / "colour"
    with BagWriter(path, "mcap") as writer:
        image = CompressedImage(format="rgb8; jpeg compressed bgr8")
        image.data = b"\xff\xd8\xff" + bytes(40)
        writer.write("/camera/camera/color/image_raw/compressed",
                     "sensor_msgs/msg/CompressedImage", 1, image)
        writer.write("/camera/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", 1,
                     CameraInfo(width=4, height=3, k=[1.0, 0, 2, 0, 1.0, 1.5, 0, 0, 1]))
    with open_bag(path) as reader:
        with pytest.raises(InputError, match="no usable camera topic"):
            find_camera_source(reader)
        with pytest.raises(InputError, match="not compressedDepth"):
            find_camera_source(reader, "/camera/camera/color/image_raw/compressed")
