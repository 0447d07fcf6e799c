"""Reading MCAP chunks directly gives rosbags' messages, in rosbags' order, or declines."""

from __future__ import annotations

import shutil
import struct
from binascii import crc32
from itertools import pairwise
from pathlib import Path

import pytest

from conftest import REPOSITORY
from vineyard_nav.tools.bags.bag_io import open_bag
from vineyard_nav.tools.bags.mcap_chunks import (
    CHUNK_HEAD,
    CRC_AT,
    FOOTER_BYTES,
    ChunkReader,
    McapError,
)
from vineyard_nav.tools.bags.record import RecordOptions, record

BAGS = REPOSITORY / "bags"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """Uncompressed chunks (the bench's bags), every stream interleaved, several chunks."""
    path = tmp_path_factory.mktemp("mcap") / "streams"
    record(RecordOptions(frames=6, output=path, streams=("cloud", "depth", "lidar"),
                         resolution=(212, 120), compress=False))
    return path


def storage(bag: Path) -> Path:
    (path,) = bag.glob("*.mcap")
    return path


def rosbags_messages(bag: Path, topics) -> list[tuple[str, int, bytes]]:
    with open_bag(bag) as reader:
        connections = [c for topic in topics for c in reader.topics[topic].connections]
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages(connections)]


def topic_sets(bag: Path) -> list[tuple[str, ...]]:
    with open_bag(bag) as reader:
        names = sorted(reader.topics)
    return [(name,) for name in names] + [tuple(names)]


@pytest.mark.parametrize("source", ["straight_cloud_mcap", "gappy_velodyne_mcap", "recorded"])
def test_messages_and_their_order_are_rosbags(source, recorded):
    bag = recorded if source == "recorded" else BAGS / source
    for topics in topic_sets(bag):
        chunks = ChunkReader.open(storage(bag), topics)
        assert chunks is not None, topics
        fast = [(topic, t, bytes(raw)) for topic, t, raw in chunks.messages()]
        assert fast == rosbags_messages(bag, topics), topics
        assert fast


def test_the_recorded_bag_has_chunks_that_meet_at_equal_times(recorded):
    chunks = ChunkReader.open(storage(recorded), topic_sets(recorded)[-1]).chunks
    assert len(chunks) >= 3
    assert any(later.start == earlier.end for earlier, later in pairwise(chunks))


def test_messages_are_views_into_one_read_of_the_chunk(recorded):
    chunks = ChunkReader.open(storage(recorded), ["/camera/camera/depth/color/points"])
    _, _, raw = next(chunks.messages())
    assert isinstance(raw, memoryview) and raw.obj is not None and len(raw.obj) > len(raw)


def test_a_topic_not_in_the_file_is_declined():
    assert ChunkReader.open(storage(BAGS / "straight_cloud_mcap"), ["/no/such/topic"]) is None


def _copy(bag: Path, target: Path) -> Path:
    shutil.copytree(bag, target)
    return storage(target)


def test_a_file_without_summary_is_left_to_rosbags(recorded, tmp_path):
    path = _copy(recorded, tmp_path / "unindexed")
    data = bytearray(path.read_bytes())
    struct.pack_into("<Q", data, len(data) - FOOTER_BYTES + 9, 0)  # summary_start = 0
    path.write_bytes(bytes(data))
    assert ChunkReader.open(path, ["/camera/camera/depth/color/points"]) is None
    assert ChunkReader.open(tmp_path / "missing.mcap", ["/x"]) is None
    path.write_bytes(b"\x89MCAP0\r\n")
    assert ChunkReader.open(path, ["/camera/camera/depth/color/points"]) is None


def test_chunk_checksums_are_checked_as_rosbags_checks_them(recorded, tmp_path):
    """rosbags writes no CRC (0); rosbag2's MCAP writer does: add one to the second chunk."""
    topic = "/camera/camera/depth/color/points"
    path = _copy(recorded, tmp_path / "crc")
    chunk = ChunkReader.open(path, [topic]).chunks[1]
    assert chunk.compression == ""
    data = bytearray(path.read_bytes())
    records = chunk.offset + CHUNK_HEAD
    struct.pack_into("<I", data, chunk.offset + CRC_AT,
                     crc32(data[records:records + chunk.uncompressed_size]))
    path.write_bytes(bytes(data))
    fast = [(t, time, bytes(raw)) for t, time, raw in ChunkReader.open(path, [topic]).messages()]
    assert fast == rosbags_messages(path.parent, [topic]) == rosbags_messages(recorded, [topic])

    data[records + 200] ^= 0xFF
    path.write_bytes(bytes(data))
    received = []
    with pytest.raises(McapError, match="checksum"):
        for item in ChunkReader.open(path, [topic]).messages():
            received.append(item)
    # The first chunk's messages came out before the damage was found, as with rosbags.
    assert received
    assert [(t, time, bytes(raw)) for t, time, raw in received] == fast[:len(received)]
    with pytest.raises(Exception, match="checksum"):
        rosbags_messages(path.parent, [topic])


def test_overlapping_chunks_are_left_to_rosbags(recorded, tmp_path, monkeypatch):
    chunks = ChunkReader.open(storage(recorded), ["/camera/camera/depth/color/points"])
    first, second = chunks.chunks[:2]
    from vineyard_nav.tools.bags import mcap_chunks

    original = mcap_chunks.ChunkReader._chunk_index

    def overlapping(content):
        chunk, counts = original(content)
        if chunk.offset == second.offset:
            chunk = mcap_chunks.Chunk(first.end - 1, chunk.end, chunk.offset, chunk.compression,
                                      chunk.compressed_size, chunk.uncompressed_size)
        return chunk, counts

    monkeypatch.setattr(mcap_chunks.ChunkReader, "_chunk_index", staticmethod(overlapping))
    assert ChunkReader.open(storage(recorded), ["/camera/camera/depth/color/points"]) is None
