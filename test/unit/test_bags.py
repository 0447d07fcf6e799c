"""Recording the simulator into bags, and reading bags back: topics, layouts, tf, truth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import REPOSITORY
from vineyard_nav.core.cloud_codec import decode_cloud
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
from vineyard_nav.tools.bags.record import RecordOptions, quaternion_from_rotation, record

BAGS = REPOSITORY / "bags"
SAMPLES = {
    "straight_cloud_mcap": ("mcap", "cloud", "realsense"),
    "misaligned_depth_db3": ("sqlite3", "depth", "16UC1"),
    "gappy_velodyne_mcap": ("mcap", "cloud", "velodyne"),
}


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
        total += sum(item.stat().st_size for item in directory.iterdir())
    assert total < 8e6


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
