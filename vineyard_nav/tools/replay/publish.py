"""`vineyard-nav replay BAG`: the camera stream republished into the ROS graph at the recorded
pace, reliable like realsense2_camera, so the nodes run on it as on the rover. Recorded
commands (/cmd_vel) are never republished: a replay next to a live rover must not drive it."""

from __future__ import annotations

import importlib
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vineyard_nav.core.transforms import is_optical_frame
from vineyard_nav.tools.bags.bag_io import (
    TF_MESSAGE,
    CameraSource,
    InputError,
    chain_to_base,
    find_camera_source,
    open_bag,
    static_transforms,
)
from vineyard_nav.tools.replay import PROGRAM
from vineyard_nav.tools.replay.extrinsics import mount_parameters


def _message_class(msgtype: str):
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def _restamped(reader, raw: bytes, msgtype: str, nanoseconds: int) -> bytes:
    """Deserialise, put the new stamp in the header, serialise (what --restamp means)."""
    message = reader.deserialize(raw, msgtype)
    if not hasattr(message, "header"):
        return raw
    sec, nanosec = divmod(int(nanoseconds), 10**9)
    message.header.stamp = reader.typestore.types["builtin_interfaces/msg/Time"](
        sec=sec, nanosec=nanosec)
    return bytes(reader.typestore.serialize_cdr(message, msgtype))


@dataclass
class PublishOptions:
    topic: str | None = None
    rate: float = 1.0
    loop: bool = False
    restamp: bool = False
    wait: float = 2.0


def publish(bag: Path, options: PublishOptions, context=None) -> int:
    """Play the camera stream into the ROS graph until the end (or Ctrl-C with --loop)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    if not (options.rate > 0.0 and math.isfinite(options.rate)):
        raise InputError(f"--rate must be a positive number, got {options.rate}")
    with open_bag(bag) as reader:
        source = find_camera_source(reader, options.topic)
        own_context = context is None
        if own_context:
            from rclpy.context import Context

            context = Context()
            rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("bag_replay", context=context)
        published = [0]
        passes = 0
        try:
            publishers = _publishers(node, reader, source)
            _wait_for_subscribers([publishers[topic] for topic in source.topics], options.wait)
            stamps = (", re-stamped" if options.restamp else " with the recorded stamps (the "
                      "row detector then needs max_frame_age 0)")
            print(f"{PROGRAM}: playing {source.describe()} at {options.rate:g}x"
                  f"{', looping' if options.loop else ''}{stamps}; the row detector reads it "
                  f"with input {source.kind}", file=sys.stderr, flush=True)
            while passes == 0 or options.loop:
                _play_once(reader, publishers, options, published)
                passes += 1
        except KeyboardInterrupt:
            print(f"{PROGRAM}: stopped", file=sys.stderr)
        finally:
            node.destroy_node()
            if own_context:
                rclpy.try_shutdown(context=context)
        print(f"{PROGRAM}: published {published[0]} messages, {passes} complete "
              f"pass{'' if passes == 1 else 'es'}", file=sys.stderr)
    return 0


def _publishers(node, reader, source: CameraSource) -> dict[str, Any]:
    """Reliable depth 10 as realsense2_camera offers; /tf_static latched as tf2 does."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    publishers: dict[str, Any] = {}
    for topic in source.topics:
        publishers[topic] = node.create_publisher(
            _message_class(reader.topics[topic].msgtype), topic, reliable)
    for topic, info in reader.topics.items():
        if info.msgtype != TF_MESSAGE or not topic.endswith("tf_static"):
            continue
        try:
            publishers[topic] = node.create_publisher(_message_class(TF_MESSAGE), topic, latched)
        except ImportError:
            matrix = chain_to_base(static_transforms(reader), "base_link", source.frame_id)
            hint = "" if matrix is None else " (from it: " + ", ".join(
                f"{k}={v:g}" for k, v in mount_parameters(
                    matrix, is_optical_frame(source.frame_id)).items()) + ")"
            print(f"{PROGRAM}: tf2_msgs is not installed, {topic} is not republished; the "
                  f"nodes take the camera mount from their camera_* parameters{hint}",
                  file=sys.stderr)
    return publishers


def _wait_for_subscribers(publishers: list[Any], timeout: float) -> None:
    """Reliable but volatile: frames sent before a subscriber has matched are lost."""
    deadline = time.monotonic() + timeout
    while not all(p.get_subscription_count() for p in publishers) and (
            time.monotonic() < deadline):
        time.sleep(0.05)


def _play_once(reader, publishers: dict[str, Any], options: PublishOptions,
               published: list[int]) -> None:
    """One pass through the bag at the recorded pace; published[0] counts what went out."""
    connections = [c for topic in publishers for c in reader.topics[topic].connections]
    start_wall, start_clock = time.monotonic(), time.time_ns()
    first_log = None
    for connection, log_time, raw in reader.messages(connections=connections):
        first_log = log_time if first_log is None else first_log
        offset = (log_time - first_log) * 1e-9 / options.rate
        while (remaining := start_wall + offset - time.monotonic()) > 0.0:
            time.sleep(min(remaining, 0.05))
        data = bytes(raw)
        if options.restamp:
            try:
                data = _restamped(reader, data, connection.msgtype,
                                  start_clock + offset * 1e9)
            except Exception:  # a frame that cannot be re-stamped is skipped, not fatal
                continue
        publishers[connection.topic].publish(data)
        published[0] += 1
