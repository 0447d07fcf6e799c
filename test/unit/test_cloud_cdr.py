"""The PointCloud2 CDR fast path reads every cloud exactly as rosbags does, or declines."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import REPOSITORY
from vineyard_nav.core.cloud_codec import FLOAT32, UINT16, FieldSpec, decode_cloud
from vineyard_nav.tools.bags.bag_io import TYPESTORE, open_bag
from vineyard_nav.tools.bags.cloud_cdr import (
    POINTCLOUD2,
    cloud_xyz,
    parse_pointcloud2,
    standard_layout,
)
from vineyard_nav.tools.bags.record import RecordOptions, record

BAGS = REPOSITORY / "bags"
CLOUD_TOPICS = ("/camera/camera/depth/color/points", "/velodyne_points")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """The bench's own kind of bag (uncompressed RealSense cloud) plus a Velodyne stream."""
    path = tmp_path_factory.mktemp("cdr") / "clouds"
    record(RecordOptions(frames=3, output=path, streams=("cloud", "lidar"),
                         resolution=(106, 60), compress=False))
    return path


def cloud_messages(bag: Path) -> list[bytes]:
    with open_bag(bag) as reader:
        assert standard_layout(reader.typestore, TYPESTORE)
        connections = [c for topic in CLOUD_TOPICS if topic in reader.topics
                       for c in reader.topics[topic].connections]
        return [bytes(raw) for _, _, raw in reader.messages(connections=connections)]


def assert_same_cloud(fast, slow) -> None:
    assert (fast.header.stamp.sec, fast.header.stamp.nanosec) == (
        slow.header.stamp.sec, slow.header.stamp.nanosec)
    assert fast.header.frame_id == slow.header.frame_id
    assert (fast.height, fast.width, fast.point_step, fast.row_step) == (
        slow.height, slow.width, slow.point_step, slow.row_step)
    assert [(f.name, f.offset, f.datatype, f.count) for f in fast.fields] == [
        (f.name, f.offset, f.datatype, f.count) for f in slow.fields]
    assert (fast.is_bigendian, fast.is_dense) == (bool(slow.is_bigendian), bool(slow.is_dense))
    assert fast.data.dtype == np.uint8 and bytes(fast.data) == bytes(slow.data)


@pytest.mark.parametrize("source", ["straight_cloud_mcap", "gappy_velodyne_mcap", "recorded"])
def test_every_cloud_of_the_bags_reads_as_rosbags_reads_it(source, recorded):
    bag = recorded if source == "recorded" else BAGS / source
    messages = cloud_messages(bag)
    assert messages
    layouts = set()
    for raw in messages:
        fast, slow = parse_pointcloud2(raw), TYPESTORE.deserialize_cdr(raw, POINTCLOUD2)
        assert fast is not None
        assert_same_cloud(fast, slow)
        assert np.shares_memory(fast.data, np.frombuffer(raw, np.uint8))  # no copy
        points_fast, points_slow = cloud_xyz(fast), decode_cloud(slow).xyz
        assert points_fast is not None and points_fast.dtype == points_slow.dtype
        assert points_fast.flags.c_contiguous and points_fast.flags.aligned
        np.testing.assert_array_equal(points_fast, points_slow)
        layouts.add((fast.point_step, fast.height > 1))
    if source == "recorded":  # RealSense (step 20, unorganised) and Velodyne (22, organised)
        assert layouts == {(20, False), (22, True)}


@pytest.fixture(scope="module")
def small_cloud() -> bytes:
    """A short Velodyne-layout cloud: odd point_step, organised, a non-ASCII frame id."""
    types = TYPESTORE.types
    fields = [types["sensor_msgs/msg/PointField"](name=name, offset=offset, datatype=datatype,
                                                  count=1)
              for name, offset, datatype in (("x", 0, 7), ("y", 4, 7), ("z", 8, 7),
                                             ("ring", 12, 4), ("t", 14, 7))]
    data = np.arange(2 * 3 * 18, dtype=np.uint8)
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=1_750_000_001, nanosec=5), frame_id="vé")
    message = types[POINTCLOUD2](header=header, height=2, width=3, fields=fields,
                                 is_bigendian=False, point_step=18, row_step=54, data=data,
                                 is_dense=True)
    return bytes(TYPESTORE.serialize_cdr(message, POINTCLOUD2))


def test_a_small_hand_made_cloud_matches_rosbags(small_cloud):
    fast = parse_pointcloud2(small_cloud)
    assert fast is not None and fast.header.frame_id == "vé"
    assert_same_cloud(fast, TYPESTORE.deserialize_cdr(small_cloud, POINTCLOUD2))


def test_big_endian_messages_are_left_to_rosbags(small_cloud):
    message = TYPESTORE.deserialize_cdr(small_cloud, POINTCLOUD2)
    big = bytes(TYPESTORE.serialize_cdr(message, POINTCLOUD2, little_endian=False))
    assert parse_pointcloud2(big) is None
    assert TYPESTORE.deserialize_cdr(big, POINTCLOUD2).width == 3


def test_every_truncation_and_long_trailing_bytes_are_declined(small_cloud):
    for length in range(len(small_cloud)):
        assert parse_pointcloud2(small_cloud[:length]) is None, length
    # rosbags tolerates up to 3 bytes of end padding, and so does the fast path.
    for extra in range(4):
        assert parse_pointcloud2(small_cloud + b"\0" * extra) is not None
    assert parse_pointcloud2(small_cloud + b"\0" * 4) is None


def test_a_bag_with_another_pointcloud2_definition_does_not_use_the_fast_path():
    other = SimpleNamespace(fielddefs=dict(TYPESTORE.fielddefs))
    other.fielddefs[POINTCLOUD2] = ([], TYPESTORE.fielddefs[POINTCLOUD2][1][:-1])
    assert not standard_layout(other, TYPESTORE)
    assert not standard_layout(object(), TYPESTORE)
    assert standard_layout(TYPESTORE, TYPESTORE)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_whenever_the_fast_path_answers_on_damaged_bytes_rosbags_agrees(small_cloud, data):
    raw = bytearray(small_cloud)
    for _ in range(data.draw(st.integers(1, 4))):
        raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    raw = bytes(raw)
    fast = parse_pointcloud2(raw)
    if fast is None:
        return
    assert_same_cloud(fast, TYPESTORE.deserialize_cdr(raw, POINTCLOUD2))


# Points ---------------------------------------------------------------------------------------
SPECIAL = st.sampled_from([np.nan, np.inf, -np.inf, 0.0, -0.0, 1e38, -3.4e38, 1.5])


@st.composite
def clouds(draw):
    """Clouds with x y z float32 at 0/4/8 (or not), extra fields, row padding, bad values."""
    standard = draw(st.booleans())
    extra = draw(st.integers(0, 12))
    point_step = 12 + extra
    fields = [FieldSpec("x", 0, FLOAT32), FieldSpec("y", 4, FLOAT32), FieldSpec("z", 8, FLOAT32)]
    if not standard:
        fields = draw(st.sampled_from([
            [FieldSpec("x", 0, FLOAT32), FieldSpec("y", 4, FLOAT32), FieldSpec("z", 8, UINT16)],
            [FieldSpec("z", 0, FLOAT32), FieldSpec("y", 4, FLOAT32), FieldSpec("x", 8, FLOAT32)],
            [FieldSpec("x", 0, FLOAT32), FieldSpec("y", 4, FLOAT32)],
            [FieldSpec("x", 0, FLOAT32, 3)],
        ]))
    if extra >= 4:
        fields.append(FieldSpec("rgb", 12, FLOAT32))
    height, width = draw(st.integers(1, 4)), draw(st.integers(0, 6))
    row_step = width * point_step + draw(st.integers(0, 5))
    data = np.frombuffer(draw(st.binary(min_size=height * row_step,
                                        max_size=height * row_step)), np.uint8).copy()
    for _ in range(draw(st.integers(0, 6))):
        if width:
            row, column, axis = (draw(st.integers(0, height - 1)),
                                 draw(st.integers(0, width - 1)), draw(st.integers(0, 2)))
            at = row * row_step + column * point_step + 4 * axis
            data[at:at + 4] = np.array([draw(SPECIAL)], "<f4").view(np.uint8)
    return SimpleNamespace(fields=fields, height=height, width=width, point_step=point_step,
                           row_step=row_step, is_bigendian=False, data=data)


@settings(max_examples=300, deadline=None)
@given(clouds())
def test_cloud_xyz_is_decode_cloud_xyz_bit_for_bit_or_declines(message):
    points = cloud_xyz(message)
    standard = [(f.name, f.offset, f.datatype, f.count) for f in message.fields[:3]] == [
        ("x", 0, FLOAT32, 1), ("y", 4, FLOAT32, 1), ("z", 8, FLOAT32, 1)]
    assert (points is not None) == standard
    try:
        expected = decode_cloud(message).xyz
    except ValueError:  # no x/y/z, or a count of 3: declined above, the fallback raises
        assert points is None
        return
    if points is not None:
        assert points.dtype == expected.dtype and points.shape == expected.shape
        assert points.tobytes() == expected.tobytes()


def test_cloud_xyz_raises_what_decode_cloud_raises():
    message = SimpleNamespace(fields=[FieldSpec("x", 0, FLOAT32), FieldSpec("y", 4, FLOAT32),
                                      FieldSpec("z", 8, FLOAT32)], height=1, width=3,
                              point_step=12, row_step=36, is_bigendian=False,
                              data=np.zeros(30, np.uint8))
    with pytest.raises(ValueError, match="data length") as fast:
        cloud_xyz(message)
    with pytest.raises(ValueError) as slow:
        decode_cloud(message)
    assert str(fast.value) == str(slow.value)
