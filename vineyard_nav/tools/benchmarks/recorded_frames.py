"""A recorded camera stream held in memory frame by frame, for the benches that replay it.

`vineyard-nav bench graph` publishes these frames through the live graph and the frame-cost
bench hands them to the nodes' decoders on one thread; both read the bag the same way, so
the reading lives here, apart from either bench.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class RecordedFrame:
    messages: list[tuple[str, bytearray]]  # (topic, CDR) in publication order


def load_frames(path: Path) -> tuple[list[RecordedFrame], dict[str, str]]:
    """Every camera message of the bag grouped by its recorded time; with the types."""
    from vineyard_nav.tools.bags.bag_io import find_camera_source, open_bag

    with open_bag(path) as reader:
        source = find_camera_source(reader, None)
        types = {topic: reader.topics[topic].msgtype for topic in source.topics}
        connections = [c for topic in source.topics for c in reader.topics[topic].connections]
        grouped: dict[int, RecordedFrame] = {}
        for connection, log_time, raw in reader.messages(connections=connections):
            frame = grouped.setdefault(log_time, RecordedFrame([]))
            frame.messages.append((connection.topic, bytearray(raw)))
    frames = [grouped[key] for key in sorted(grouped)]
    for frame in frames:  # camera_info before its image, as the driver does
        frame.messages.sort(key=lambda item: not item[0].endswith("camera_info"))
    return frames, types
