"""Messages straight out of an indexed MCAP file's chunks, without a copy per message.

rosbags' MCAP reader copies every message three times on its way out (the chunk, the record,
its payload), each copy holding the GIL: milliseconds of CPU a frame for a 7 MB 848x480
cloud (`vineyard-nav bench replay`, column read, measures the whole read). This reader maps
the file and hands out memoryviews into the mapping (into the decompressed chunk for
compressed ones), checking each chunk's CRC as rosbags does: the only copy left of an
uncompressed cloud is the x, y, z the row fitter gets. The mapping lives as long as any view
into it (it is never closed explicitly); a file truncated while being replayed would fault,
as any memory-mapped reader would.

It yields what rosbags would, in the same order: the wanted channels' messages within each
chunk's time range, sorted by log time inside a chunk, chunk after chunk. It only takes files
where that order is certain (a summary with chunk indexes, chunks that do not overlap in time,
a compression rosbags knows); for anything else ChunkReader.open returns None and the caller
reads through rosbags, so unusual or damaged files behave exactly as with rosbags alone.
"""

from __future__ import annotations

import mmap
import os
import struct
from binascii import crc32
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

try:  # the decompressors rosbags itself uses, so both readers accept the same chunks
    from rosbags.rosbag2.storage_mcap import DECOMPRESSORS
except ImportError:  # pragma: no cover - a rosbags without it: uncompressed chunks only
    DECOMPRESSORS = {"": lambda data, _: data}

MAGIC = b"\x89MCAP0\r\n"
FOOTER = b"\x02\x14\x00\x00\x00\x00\x00\x00\x00"  # opcode 0x02, length 20
FOOTER_BYTES = len(FOOTER) + 20 + len(MAGIC)
OP_CHANNEL, OP_MESSAGE, OP_CHUNK_INDEX = 0x04, 0x05, 0x08
SUMMARY_END = (0x02, 0x0E)  # footer, summary offsets: where rosbags stops reading the index
RECORD = struct.Struct("<BQ")  # opcode, content length
MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
CHUNK_INDEX = struct.Struct("<QQQQ")  # start, end, chunk offset, chunk length
INDEX_ENTRY = struct.Struct("<HQ")  # channel id, offset of its message index
CHUNK_HEAD = 9 + 40  # record header, then start, end, size, crc, compression length...
CRC_AT = 9 + 24


class McapError(Exception):
    """A damaged chunk: what rosbags would have raised reading it."""


@dataclass(frozen=True, slots=True)
class Chunk:
    start: int
    end: int
    offset: int
    compression: str
    compressed_size: int
    uncompressed_size: int


def _string(data: memoryview, pos: int) -> tuple[str, int]:
    (length,) = struct.unpack_from("<I", data, pos)
    end = pos + 4 + length
    if end > len(data):
        raise ValueError("string past the end of its record")
    return bytes(data[pos + 4:end]).decode(), end


def _channel_counts(offsets: dict[int, int], end_of_indexes: int) -> dict[int, int]:
    """Messages per channel from the message index offsets, computed as rosbags does."""
    ordered = sorted((offset, channel) for channel, offset in offsets.items())
    ends = [offset for offset, _ in ordered[1:]] + [end_of_indexes]
    return {channel: (end - offset - 15) // 16
            for (offset, channel), end in zip(ordered, ends, strict=True)
            if end - offset - 15}


class ChunkReader:
    """The chunks of one MCAP file that hold the wanted topics, from its summary section."""

    def __init__(self, path: Path, topics: dict[int, str], chunks: list[Chunk]) -> None:
        self.path, self.topics, self.chunks = path, topics, chunks

    @classmethod
    def open(cls, path: Path, topics: Collection[str]) -> ChunkReader | None:
        """The reader, or None when rosbags should read the file instead."""
        try:
            with Path(path).open("rb") as handle:
                size = os.fstat(handle.fileno()).st_size
                if size < len(MAGIC) + FOOTER_BYTES:
                    return None
                handle.seek(size - FOOTER_BYTES)
                footer = handle.read(FOOTER_BYTES)
                if footer[:9] != FOOTER or footer[-8:] != MAGIC:
                    return None
                (summary_start,) = struct.unpack_from("<Q", footer, 9)
                if not len(MAGIC) < summary_start <= size - FOOTER_BYTES:
                    return None  # no summary: rosbags scans the whole file
                handle.seek(summary_start)
                summary = memoryview(handle.read(size - FOOTER_BYTES - summary_start))
            return cls._from_summary(Path(path), summary, set(topics))
        except (OSError, ValueError, struct.error, UnicodeDecodeError):
            return None

    @classmethod
    def _from_summary(cls, path: Path, summary: memoryview,
                      topics: set[str]) -> ChunkReader | None:
        channels: dict[int, str] = {}
        indexed: list[tuple[Chunk, dict[int, int]]] = []
        pos = 0
        while pos < len(summary):
            opcode, length = RECORD.unpack_from(summary, pos)
            if opcode in SUMMARY_END:
                break
            content = summary[pos + RECORD.size:pos + RECORD.size + length]
            if len(content) != length:
                raise ValueError("truncated summary record")
            if opcode == OP_CHANNEL:
                (channel,) = struct.unpack_from("<H", content, 0)
                channels[channel] = _string(content, 4)[0]
            elif opcode == OP_CHUNK_INDEX:
                indexed.append(cls._chunk_index(content))
            pos += RECORD.size + length
        wanted = {channel: topic for channel, topic in channels.items() if topic in topics}
        chunks = sorted((chunk for chunk, counts in indexed
                         if any(counts.get(channel, 0) for channel in wanted)),
                        key=lambda chunk: chunk.offset)
        if not chunks or any(chunk.compression not in DECOMPRESSORS for chunk in chunks):
            return None
        if any(later.start < earlier.end for earlier, later in pairwise(chunks)):
            return None  # overlapping chunks: rosbags interleaves them, leave it to rosbags
        return cls(path, wanted, chunks)

    @staticmethod
    def _chunk_index(content: memoryview) -> tuple[Chunk, dict[int, int]]:
        start, end, offset, length = CHUNK_INDEX.unpack_from(content, 0)
        (table_bytes,) = struct.unpack_from("<I", content, 32)
        table = content[36:36 + table_bytes]
        offsets = dict(INDEX_ENTRY.iter_unpack(table))
        pos = 36 + table_bytes
        (index_length,) = struct.unpack_from("<Q", content, pos)
        compression, pos = _string(content, pos + 8)
        compressed, uncompressed = struct.unpack_from("<QQ", content, pos)
        counts = _channel_counts(offsets, offset + length + index_length)
        return Chunk(start, end, offset, compression, compressed, uncompressed), counts

    def messages(self) -> Iterator[tuple[str, int, memoryview]]:
        """(topic, log time, raw CDR) of every wanted message, in rosbags' order."""
        with self.path.open("rb") as handle:
            mapped = memoryview(mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ))
        for chunk in self.chunks:
            yield from self._chunk_messages(mapped, chunk)

    def _chunk_messages(self, mapped: memoryview,
                        chunk: Chunk) -> Iterator[tuple[str, int, memoryview]]:
        head = CHUNK_HEAD + len(chunk.compression.encode())
        data = mapped[chunk.offset:chunk.offset + head + chunk.compressed_size]
        if len(data) != head + chunk.compressed_size:
            raise McapError(f"Truncated chunk at offset {chunk.offset}.")
        (crc,) = struct.unpack_from("<I", data, CRC_AT)
        body = data[head:]
        if chunk.compression:
            body = memoryview(DECOMPRESSORS[chunk.compression](bytes(body),
                                                               chunk.uncompressed_size))
        if len(body) != chunk.uncompressed_size:
            raise McapError(f"Chunk size mismatch: expected {chunk.uncompressed_size} bytes, "
                            f"got {len(body)}.")
        if crc and crc32(body) != crc:
            raise McapError("Chunk checksum mismatch.")
        found = []
        pos = 0
        try:
            while pos < len(body):
                opcode, length = RECORD.unpack_from(body, pos)
                pos += RECORD.size
                if pos + length > len(body):
                    raise McapError(f"Truncated record in the chunk at offset {chunk.offset}.")
                if opcode == OP_MESSAGE:
                    channel, _, log_time, _ = MESSAGE.unpack_from(body, pos)
                    if chunk.start <= log_time <= chunk.end and channel in self.topics:
                        found.append((log_time, channel,
                                      body[pos + MESSAGE.size:pos + length]))
                pos += length
        except struct.error as error:
            raise McapError(f"Damaged chunk at offset {chunk.offset}: {error}") from error
        found.sort(key=lambda item: item[0])  # stable, as rosbags sorts
        for log_time, channel, raw in found:
            yield self.topics[channel], log_time, raw
