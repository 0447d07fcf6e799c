"""ROS 2 bags in and out with rosbags, so replay and recording need neither the ros2 CLI nor tf2.

rosbags reads both storage formats (sqlite3 .db3 and MCAP) into plain dataclasses that the
core's decoders accept as they are, and writes bags that `ros2 bag play` can also read. Every
way a bag can be unusable ends in InputError with a one-line reason, because the replay tool's
contract is "clear message, exit 2", not a traceback.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import Stores, get_typestore

from vineyard_nav.core.cloud_codec import decode_cloud
from vineyard_nav.core.compressed_depth import (
    decode_compressed_depth,
    is_compressed_depth,
    parse_format,
)
from vineyard_nav.core.depth import (
    DepthProjector,
    Intrinsics,
    depth_image_metres,
    without_origin_points,
)
from vineyard_nav.core.pixel_stride import FITTER_PIXELS, pixel_stride
from vineyard_nav.core.transforms import rotation_from_quaternion
from vineyard_nav.tools.bags.cloud_cdr import cloud_xyz, parse_pointcloud2, standard_layout
from vineyard_nav.tools.bags.mcap_chunks import ChunkReader

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_TYPES = (POINTCLOUD2, IMAGE, COMPRESSED_IMAGE)
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
# Bags recorded from a running graph also hold our own outputs; they are not camera input.
OUTPUT_TOPIC_WORDS = ("obstacle", "/row/", "markers")
# Used when a bag carries no message definitions (old sqlite3 bags).
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class InputError(Exception):
    """Input the tools cannot use at all (bag, topic, parameters): the message is one line."""


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return text if len(text) <= 200 else text[:197] + "..."


# Opening and describing --------------------------------------------------------------------
def resolve_bag(path: Path) -> Path:
    """The bag directory: a rosbag2 bag is a folder with metadata.yaml beside its storage files,
    and people often point at the .mcap / .db3 inside it instead."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"no such bag: {path}")
    directory = path.parent if path.is_file() else path
    if not (directory / "metadata.yaml").is_file():
        raise InputError(f"{path} is not a ROS 2 bag (no metadata.yaml in {directory})")
    return directory


@contextmanager
def open_bag(path: Path) -> Iterator[AnyReader]:
    """An open AnyReader; any failure to open (corrupt metadata or storage) is an InputError."""
    directory = resolve_bag(path)
    try:
        reader = AnyReader([directory], default_typestore=TYPESTORE)
        reader.open()
    except Exception as error:  # corrupt files surface as many exception types
        raise InputError(f"cannot read bag {path}: {_one_line(error)}") from error
    try:
        yield reader
    finally:
        reader.close()


def storage_of(directory: Path) -> str:
    suffixes = {item.suffix for item in directory.iterdir()}
    return "mcap" if ".mcap" in suffixes else "sqlite3" if ".db3" in suffixes else "unknown"


@dataclass(frozen=True, slots=True)
class TopicSummary:
    name: str
    msgtype: str
    count: int


def topic_summaries(reader: AnyReader) -> list[TopicSummary]:
    return [TopicSummary(name, info.msgtype or "(mixed types)", info.msgcount)
            for name, info in sorted(reader.topics.items())]


def first_message(reader: AnyReader, topic: str) -> Any | None:
    """The first message of a topic, deserialised; None when it cannot be read."""
    connections = reader.topics[topic].connections
    try:
        for connection, _, raw in reader.messages(connections=connections):
            return reader.deserialize(raw, connection.msgtype)
    except Exception:  # a broken first message just disqualifies the topic
        return None
    return None


# Choosing the camera stream -------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class CameraSource:
    """What replay reads: a cloud topic, or a depth image topic (raw or compressedDepth) with
    its CameraInfo."""

    kind: str  # "cloud", "depth" or "compressed_depth" (the row detector's input choices)
    topic: str
    layout: str  # realsense, velodyne, generic cloud, the depth encoding or the format
    frame_id: str
    info_topic: str | None = None

    @property
    def topics(self) -> tuple[str, ...]:
        return (self.topic,) if self.info_topic is None else (self.topic, self.info_topic)

    def describe(self) -> str:
        info = f" + {self.info_topic}" if self.info_topic else ""
        return f"{self.topic}{info} ({self.kind}, {self.layout}, frame '{self.frame_id}')"


def cloud_layout(message: Any) -> str:
    names = [str(item.name) for item in message.fields]
    if "ring" in names:
        return "velodyne"
    if names[:3] == ["x", "y", "z"] and int(message.point_step) == 20 and "rgb" in names:
        return "realsense"
    return "generic cloud"


def _camera_info_for(image_topic: str, topics: dict[str, Any]) -> str | None:
    """realsense2_camera and most drivers publish camera_info beside the image; an
    image_transport topic (.../image_rect_raw/compressedDepth) sits one level below it."""
    infos = [name for name, info in topics.items() if info.msgtype == CAMERA_INFO]
    if topics[image_topic].msgtype == COMPRESSED_IMAGE:
        image_topic = image_topic.rsplit("/", 1)[0]
    sibling = image_topic.rsplit("/", 1)[0] + "/camera_info"
    if sibling in infos:
        return sibling
    depth_infos = [name for name in infos if "depth" in name]
    if len(depth_infos) == 1:
        return depth_infos[0]
    return infos[0] if len(infos) == 1 else None


def _candidate(reader: AnyReader, topic: str, msgtype: str) -> tuple[int, CameraSource] | None:
    """A rank (lower is better) and source for a topic that replay can use, else None."""
    if msgtype not in CAMERA_TYPES or reader.topics[topic].msgcount == 0:
        return None
    if any(word in topic for word in OUTPUT_TOPIC_WORDS):
        return None
    message = first_message(reader, topic)
    if message is None:
        return None
    frame_id = str(message.header.frame_id)
    if msgtype == POINTCLOUD2:
        layout = cloud_layout(message)
        camera_like = layout != "velodyne" and (
            frame_id.endswith("optical_frame") or "camera" in topic or "depth" in topic)
        return (0 if camera_like else 3), CameraSource("cloud", topic, layout, frame_id)
    depth = _depth_source(topic, msgtype, message, reader.topics)
    if isinstance(depth, CameraSource):
        return (1 if depth.kind == "depth" else 2), depth
    return None


def _depth_source(topic: str, msgtype: str, message: Any,
                  topics: dict[str, Any]) -> CameraSource | str:
    """The depth image source on a topic, or why the topic is none."""
    if msgtype == IMAGE:
        kind, layout = "depth", str(message.encoding)
        if layout not in DEPTH_ENCODINGS:
            return (f"image topic {topic} has encoding {layout}, not a depth encoding "
                    f"({', '.join(DEPTH_ENCODINGS)})")
    else:
        kind, layout = "compressed_depth", str(message.format)
        if not is_compressed_depth(layout):
            return (f"compressed image topic {topic} has format '{layout}', not "
                    f"compressedDepth")
        try:
            parse_format(layout)
        except ValueError as error:
            return str(error)
    info = _camera_info_for(topic, topics)
    if info is None:
        return f"depth image topic {topic} has no CameraInfo topic in the bag"
    return CameraSource(kind, topic, layout, str(message.header.frame_id), info)


def find_camera_source(reader: AnyReader, topic: str | None = None) -> CameraSource:
    """The camera stream: the given topic, else a camera cloud, a depth image + CameraInfo,
    a compressedDepth image + CameraInfo, or any other cloud (a lidar), in that order of
    preference. Colour CompressedImages (jpeg, png of rgb8) are never a camera source."""
    topics = reader.topics
    if not topics or reader.message_count == 0:
        raise InputError("the bag is empty (no messages)")
    if topic is not None:
        return _given_topic(reader, topic)
    ranked = []
    for name, info in sorted(topics.items()):
        found = _candidate(reader, name, info.msgtype or "")
        if found is not None:
            ranked.append(found)
    if not ranked:
        listing = ", ".join(f"{s.name} ({s.msgtype})" for s in topic_summaries(reader))
        raise InputError(f"no usable camera topic (a PointCloud2, or a depth Image or "
                         f"compressedDepth CompressedImage with CameraInfo) in the bag; it "
                         f"has: {listing}")
    return min(ranked, key=lambda item: item[0])[1]


def _given_topic(reader: AnyReader, topic: str) -> CameraSource:
    topics = reader.topics
    if topic not in topics:
        raise InputError(f"topic {topic} is not in the bag (topics: {', '.join(sorted(topics))})")
    msgtype = topics[topic].msgtype or ""
    if msgtype not in CAMERA_TYPES:
        raise InputError(f"topic {topic} has message type {msgtype}, which replay cannot use "
                         f"(needs {POINTCLOUD2}, a depth {IMAGE} or a compressedDepth "
                         f"{COMPRESSED_IMAGE})")
    if topics[topic].msgcount == 0:
        raise InputError(f"topic {topic} has no messages")
    message = first_message(reader, topic)
    if message is None:
        raise InputError(f"the first message on {topic} cannot be read")
    if msgtype == POINTCLOUD2:
        return CameraSource("cloud", topic, cloud_layout(message), str(message.header.frame_id))
    depth = _depth_source(topic, msgtype, message, topics)
    if not isinstance(depth, CameraSource):
        raise InputError(depth)
    return depth


# Frames -------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Frame:
    """One camera frame as points in its own frame_id."""

    index: int
    log_time: int  # nanoseconds, when the recorder received it
    stamp: float  # header stamp, seconds
    frame_id: str
    points: np.ndarray  # (N, 3) finite points
    read_seconds: float  # fetching from storage, deserialising and decoding


@dataclass(frozen=True, slots=True)
class BadFrame:
    index: int
    log_time: int
    reason: str


@dataclass
class FrameReader:
    """Turns the camera source's messages into Frames; bad ones become BadFrames, not errors."""

    reader: AnyReader
    source: CameraSource
    depth_stride: int = 0  # 0: derived from the resolution (core.pixel_stride)
    read_error: str | None = None
    _intrinsics: Intrinsics | None = None
    _projector: DepthProjector | None = field(default=None, repr=False)
    _cdr_clouds: bool = False

    def __iter__(self) -> Iterator[Frame | BadFrame]:
        # The fast CDR path only where the bag defines PointCloud2 as the standard does.
        self._cdr_clouds = self.source.kind == "cloud" and standard_layout(
            self.reader.typestore, TYPESTORE)
        index = 0
        messages = self._messages()
        while True:
            start = time.perf_counter()
            try:
                topic, msgtype, log_time, raw = next(messages)
            except StopIteration:
                return
            except Exception as error:  # a truncated or damaged storage file
                self.read_error = _one_line(error)
                return
            if topic == self.source.info_topic:
                self._camera_info(raw, msgtype)
                continue
            yield self._frame(index, log_time, raw, msgtype, start)
            index += 1

    def _messages(self) -> Iterator[tuple[str, str, int, Any]]:
        """(topic, type, log time, raw CDR): from the MCAP chunks directly where possible."""
        chunks = None
        types = {topic: self.reader.topics[topic].msgtype for topic in self.source.topics}
        storage = _single_mcap(self.reader.paths)
        if storage is not None and all(types.values()):  # no topic of mixed types
            chunks = ChunkReader.open(storage, self.source.topics)
        if chunks is not None:
            return ((topic, types[topic], log_time, raw)
                    for topic, log_time, raw in chunks.messages())
        connections = [c for topic in self.source.topics
                       for c in self.reader.topics[topic].connections]
        return ((connection.topic, connection.msgtype, log_time, raw)
                for connection, log_time, raw in self.reader.messages(connections=connections))

    def _camera_info(self, raw: bytes | memoryview, msgtype: str) -> None:
        try:
            intrinsics = Intrinsics.from_camera_info(self.reader.deserialize(raw, msgtype))
        except Exception:  # a bad CameraInfo leaves the previous one in force
            return
        if intrinsics != self._intrinsics:
            self._intrinsics = intrinsics
            # depth_stride 0: the row detector's own stride for this resolution.
            stride = pixel_stride(intrinsics.width, intrinsics.height, FITTER_PIXELS,
                                  self.depth_stride)
            self._projector = DepthProjector(intrinsics, stride=stride)

    def _frame(self, index: int, log_time: int, raw: bytes | memoryview, msgtype: str,
               start: float) -> Frame | BadFrame:
        try:
            message = parse_pointcloud2(raw) if (
                self._cdr_clouds and msgtype == POINTCLOUD2) else None
            if message is None:  # not a cloud, or one the fast path leaves to rosbags
                message = self.reader.deserialize(raw, msgtype)
            if self.source.kind == "cloud":
                points = cloud_xyz(message)
                if points is None:  # a layout the fast copy does not cover
                    points = decode_cloud(message).xyz
                # An ordered RealSense cloud marks pixels without depth by the origin.
                points = without_origin_points(points)
            elif self._projector is None:
                return BadFrame(index, log_time, "depth image before any CameraInfo")
            elif self.source.kind == "compressed_depth":
                points = self._projector.points(decode_compressed_depth(message)[0])
            else:
                points = self._projector.points(depth_image_metres(message))
            stamp = message.header.stamp
            frame_id = str(message.header.frame_id)
        except Exception as error:  # malformed data of any kind is one bad frame
            return BadFrame(index, log_time, _one_line(error))
        return Frame(index, log_time, stamp.sec + stamp.nanosec * 1e-9, frame_id, points,
                     time.perf_counter() - start)


def _single_mcap(paths: list[Path]) -> Path | None:
    """The bag's storage file when it is one MCAP file (not split, not file-compressed)."""
    if len(paths) != 1:
        return None
    files = sorted(Path(paths[0]).glob("*.mcap"))
    return files[0] if len(files) == 1 else None


# Static transforms ----------------------------------------------------------------------------
def _strip(frame: str) -> str:
    return str(frame).lstrip("/")


def static_transforms(reader: AnyReader) -> dict[str, tuple[str, np.ndarray]]:
    """child frame -> (parent frame, 4x4 parent<-child) from every TFMessage on /tf_static."""
    topics = [name for name, info in reader.topics.items()
              if info.msgtype == TF_MESSAGE and name.rstrip("/").endswith("tf_static")]
    transforms: dict[str, tuple[str, np.ndarray]] = {}
    if not topics:
        return transforms
    connections = [c for name in topics for c in reader.topics[name].connections]
    try:
        for connection, _, raw in reader.messages(connections=connections):
            for item in reader.deserialize(raw, connection.msgtype).transforms:
                translation, rotation = item.transform.translation, item.transform.rotation
                matrix = np.eye(4)
                matrix[:3, :3] = rotation_from_quaternion(rotation.x, rotation.y, rotation.z,
                                                          rotation.w)
                matrix[:3, 3] = (translation.x, translation.y, translation.z)
                transforms[_strip(item.child_frame_id)] = (_strip(item.header.frame_id), matrix)
    except Exception:  # unreadable tf_static: fall back to parameters, as with none
        return {}
    return transforms


def chain_to_base(transforms: dict[str, tuple[str, np.ndarray]], base_frame: str,
                  frame_id: str) -> np.ndarray | None:
    """4x4 base<-frame composed up the tree, or None when the frame does not reach the base."""
    frame, matrix = _strip(frame_id), np.eye(4)
    for _ in range(len(transforms) + 1):
        if frame == _strip(base_frame):
            return matrix
        if frame not in transforms:
            return None
        frame, parent_matrix = transforms[frame]
        matrix = parent_matrix @ matrix
    return None


# Writing --------------------------------------------------------------------------------------
_NO_TIME = QosTime(0, 0)


def qos(reliable: bool = True, depth: int = 10, latched: bool = False) -> Qos:
    return Qos(QosHistory.KEEP_LAST, depth,
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
               _NO_TIME, _NO_TIME, QosLiveliness.AUTOMATIC, _NO_TIME, False)


class BagWriter:
    """A rosbag2 writer that adds each topic on first use and takes rclpy or rosbags messages.

    Compression is zstd: MCAP chunk compression (the format's own), per-message for sqlite3.
    """

    def __init__(self, path: Path, storage: str = "mcap", compress: bool = True) -> None:
        plugins = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise InputError(f"storage must be mcap or sqlite3, got {storage}")
        if Path(path).exists():
            raise InputError(f"{path} exists already; remove it or pick another --output")
        self.writer = Writer(path, version=9, storage_plugin=plugins[storage])
        if compress:
            mode = CompressionMode.STORAGE if storage == "mcap" else CompressionMode.MESSAGE
            self.writer.set_compression(mode, CompressionFormat.ZSTD)
        self.writer.open()
        self.connections: dict[str, Any] = {}

    def write(self, topic: str, msgtype: str, timestamp: int, message: Any,
              offered: Qos | None = None) -> None:
        """Serialise with rclpy for rclpy messages (the nodes' own bytes), else with rosbags."""
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(
                topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=[offered or qos()])
        if isinstance(message, bytes | memoryview):
            data = message
        elif type(message).__module__.startswith("rosbags"):
            data = TYPESTORE.serialize_cdr(message, msgtype)
        else:
            from rclpy.serialization import serialize_message

            data = serialize_message(message)
        self.writer.write(self.connections[topic], int(timestamp), data)

    def close(self) -> None:
        self.writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exception: object) -> None:
        self.close()
