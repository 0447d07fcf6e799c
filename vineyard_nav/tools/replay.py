"""`vineyard-nav replay BAG`: a recorded camera stream, live into the graph or offline.

Publish mode (default) republishes the camera topics at the recorded rate, reliable like
realsense2_camera, so the nodes run on it as on the rover. Offline mode runs the row fitter
and the NMPC in-process on every frame as fast as it can and writes per-frame results, a
summary and plots. Recorded commands (/cmd_vel) are never republished: a replay next to a
live rover must not drive it.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import json
import math
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Iterable, Iterator
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from vineyard_nav.core.geometry import Lane
from vineyard_nav.core.nmpc_controller import NmpcController
from vineyard_nav.core.row_fitting import RowFitResult, RowFitter
from vineyard_nav.core.transforms import (
    OPTICAL_TO_BODY,
    camera_to_base_matrix,
    is_optical_frame,
    rpy_from_rotation,
    transform_points,
)
from vineyard_nav.parameters import check_all, defaults
from vineyard_nav.tools.bag_io import (
    TF_MESSAGE,
    BadFrame,
    CameraSource,
    Frame,
    FrameReader,
    InputError,
    chain_to_base,
    compare_to_truth,
    find_camera_source,
    open_bag,
    read_ground_truth,
    resolve_bag,
    static_transforms,
    storage_of,
    topic_summaries,
)
from vineyard_nav.tools.prefetch import Prefetcher

PROGRAM = "vineyard-nav replay"
CAMERA_RATE = 30.0
MAX_ELAPSED = 0.5


# Parameters -----------------------------------------------------------------------------------
def load_parameter_file(path: Path | None, node: str) -> dict[str, Any]:
    """The `/**` section, then the node's own (`/**/node`, `node`, `/ns/node`), merged."""
    if path is None:
        return {}
    if not Path(path).is_file():
        raise InputError(f"no parameters file {path}")
    try:
        document = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as error:
        raise InputError(f"parameters file {path} is not valid YAML: {error}") from error
    if not isinstance(document, dict):
        raise InputError(f"parameters file {path} is not a ROS 2 parameters file")
    ordered = [key for key in document if key == "/**"]
    ordered += [key for key in document if key != "/**" and str(key).rsplit("/", 1)[-1] == node]
    values: dict[str, Any] = {}
    for key in ordered:
        section = document[key]
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            values.update(section["ros__parameters"])
    return values


def node_values(specs, path: Path | None, node: str) -> dict[str, Any]:
    """The node's declared defaults with the file's values on top, checked like the node."""
    values = defaults(specs)
    names = set(values)
    values.update({k: v for k, v in load_parameter_file(path, node).items() if k in names})
    reasons = check_all(specs, values)
    if reasons:
        raise InputError(f"parameters file {path}: {'; '.join(reasons)}")
    return values


@dataclass(frozen=True)
class Settings:
    """Everything the offline pipeline is configured with, from one parameters file."""

    detector: dict[str, Any]
    controller: dict[str, Any]
    params_path: Path | None

    @classmethod
    def load(cls, path: Path | None) -> Settings:
        from vineyard_nav.nodes import nmpc_controller, row_detector

        detector = node_values(row_detector.SPECS, path, "row_detector")
        controller = node_values(nmpc_controller.SPECS, path, "nmpc_controller")
        try:
            row_detector.fitter_config(detector)
            nmpc_controller.nmpc_config(controller)
        except ValueError as error:
            raise InputError(f"parameters file {path}: {error}") from error
        return cls(detector, controller, path)

    def row_fitter(self) -> RowFitter:
        from vineyard_nav.nodes.row_detector import fitter_config

        return RowFitter(fitter_config(self.detector))

    def nmpc_controller(self) -> NmpcController:
        from vineyard_nav.nodes.nmpc_controller import nmpc_config

        return NmpcController(nmpc_config(self.controller))


# Extrinsics -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Extrinsics:
    """base<-frame for each frame id the stream uses, and where it came from."""

    transforms: dict[str, tuple[str, np.ndarray]]
    settings: Settings
    cache: dict[str, tuple[np.ndarray, str]] = field(default_factory=dict)

    def matrix(self, frame_id: str) -> tuple[np.ndarray, str]:
        if frame_id not in self.cache:
            base = self.settings.detector["base_frame"]
            chained = chain_to_base(self.transforms, base, frame_id)
            if chained is not None:
                self.cache[frame_id] = (chained, "tf_static")
            else:
                mount = [self.settings.detector[f"camera_{axis}"]
                         for axis in ("x", "y", "z", "roll", "pitch", "yaw")]
                origin = (f"parameters {self.settings.params_path}"
                          if self.settings.params_path else "default camera_* parameters")
                self.cache[frame_id] = (camera_to_base_matrix(
                    *mount, optical=is_optical_frame(frame_id)), origin)
        return self.cache[frame_id]


def mount_parameters(matrix: np.ndarray, optical: bool) -> dict[str, float]:
    """camera_x..camera_yaw that reproduce a base<-frame transform (the nodes' parameters)."""
    rotation = matrix[:3, :3] @ OPTICAL_TO_BODY.T if optical else matrix[:3, :3]
    roll, pitch, yaw = rpy_from_rotation(rotation)
    values = dict(zip(("x", "y", "z"), (float(v) for v in matrix[:3, 3]), strict=True))
    values.update(roll=roll, pitch=pitch, yaw=yaw)
    return {f"camera_{k}": round(v, 6) + 0.0 for k, v in values.items()}


# Offline --------------------------------------------------------------------------------------
def _line(line) -> tuple[float | None, float | None]:
    return (None, None) if line is None else (float(line.slope), float(line.intercept))


@dataclass
class Snapshot:
    """One frame kept whole for the top-view plot."""

    index: int
    stamp: float
    points: np.ndarray  # (N, 3) in the fitter's levelled rover frame
    result: RowFitResult
    trajectory: np.ndarray | None


@dataclass(frozen=True, slots=True)
class Fitted:
    """A frame after the row fit, waiting for its NMPC step."""

    frame: Frame
    result: RowFitResult
    matrix: np.ndarray  # the frame's points into the fitter's frame
    seconds: float


class FrameProcessor:
    """Row fit then NMPC step per frame, wired as row_detector and nmpc_controller wire them."""

    def __init__(self, settings: Settings, extrinsics: Extrinsics) -> None:
        self.fitter = settings.row_fitter()
        self.controller = settings.nmpc_controller()
        self.extrinsics = extrinsics
        self.base_frame = settings.detector["base_frame"]
        self.command = (0.0, 0.0)
        self.previous_stamp: float | None = None

    def fit(self, frame: Frame) -> tuple[RowFitResult, np.ndarray]:
        """The fit and the transform taking the frame's points into the fitter's frame."""
        if frame.frame_id == self.base_frame:
            return self.fitter.fit(frame.points), np.eye(4)
        matrix, _ = self.extrinsics.matrix(frame.frame_id)
        if is_optical_frame(frame.frame_id):
            return self.fitter.fit_camera(frame.points, matrix), matrix
        # A lidar's own z <= 0 is not "no depth": transform first, then fit in base_link.
        return self.fitter.fit(transform_points(frame.points, matrix)), matrix

    def fit_timed(self, frame: Frame) -> Fitted:
        start = time.perf_counter()
        result, matrix = self.fit(frame)
        return Fitted(frame, result, matrix, time.perf_counter() - start)

    def fitted(self, items: Iterable[Frame | BadFrame]) -> Iterator[Fitted | BadFrame]:
        """The fit stage on its own, so that it can run a frame ahead of the NMPC; bad frames
        pass through in their place."""
        for item in items:
            yield item if isinstance(item, BadFrame) else self.fit_timed(item)

    def control(self, fitted: Fitted) -> tuple[dict[str, Any], RowFitResult, Any, np.ndarray]:
        """The NMPC step on a fitted frame, and the frame's record."""
        frame, result = fitted.frame, fitted.result
        start = time.perf_counter()
        step = None
        if result.status.has_lane and result.lane is not None:
            elapsed = None
            if self.previous_stamp is not None:
                elapsed = min(max(frame.stamp - self.previous_stamp, 0.0), MAX_ELAPSED)
            borders = Lane(result.left_border, result.right_border)
            step = self.controller.step(result.lane, borders, result.obstacle_points[:, :2],
                                        previous_command=self.command, elapsed=elapsed)
            self.command = step.command
        else:
            self.controller.reset()
            self.command = (0.0, 0.0)
        self.previous_stamp = frame.stamp
        done = time.perf_counter()
        record = self._record(frame, result, step, fitted.seconds, done - start)
        return record, result, step, fitted.matrix

    def _record(self, frame: Frame, result: RowFitResult, step, fit_seconds: float,
                nmpc_seconds: float) -> dict[str, Any]:
        lane = result.lane
        left, right = _line(result.left_border), _line(result.right_border)
        lane_left, lane_right = _line(lane.left if lane else None), _line(
            lane.right if lane else None)
        record: dict[str, Any] = {
            "index": frame.index, "stamp": round(frame.stamp, 6),
            "log_time": frame.log_time * 1e-9, "points": len(frame.points),
            "status": result.status.value, "synthesised_side": result.synthesised_side or "",
            "left_slope": left[0], "left_intercept": left[1],
            "right_slope": right[0], "right_intercept": right[1],
            "lane_left_slope": lane_left[0], "lane_left_intercept": lane_left[1],
            "lane_right_slope": lane_right[0], "lane_right_intercept": lane_right[1],
            "row_width": result.row_width, "obstacle_count": len(result.obstacle_points)
            if result.status.has_lane else 0,
            "v": self.command[0], "omega": self.command[1],
            "nmpc_status": step.status if step else "no_lane",
            "nmpc_success": bool(step.success) if step else False,
            "nmpc_fallback": step.fallback.value if step else "",
            "solve_ms": step.solve_time * 1e3 if step else None,
            "read_ms": frame.read_seconds * 1e3, "fit_ms": fit_seconds * 1e3,
            "nmpc_ms": nmpc_seconds * 1e3,
            "frame_ms": (frame.read_seconds + fit_seconds + nmpc_seconds) * 1e3,
        }
        record.update({f"stage_{name}_ms": seconds * 1e3
                       for name, seconds in result.stage_times.items() if name != "total"})
        return record


@dataclass
class OfflineRun:
    source: CameraSource
    records: list[dict[str, Any]]
    summary: dict[str, Any]
    snapshot: Snapshot | None
    files: list[Path] = field(default_factory=list)


def run_offline(bag: Path, topic: str | None = None, params: Path | None = None,
                output: Path | None = None, plots: bool = True, progress: bool = True,
                overlap: bool = True) -> OfflineRun:
    """Every frame through the fitter and the NMPC; outputs written when output is given.

    With overlap, reading and the row fit run in a second thread a frame or two ahead of the
    NMPC, so the two use both cores (the same results, in the same order, as the sequential
    loop without it). Measured on the quiet 2-core machine at 848x480: about 60 frames/s
    sequential, 80 overlapped; a third thread (reading apart from the fit) was no faster and
    used more CPU, the GIL being what the threads then wait for.
    """
    from tqdm import tqdm

    settings = Settings.load(params)
    with open_bag(bag) as reader, ExitStack() as stages:
        source = find_camera_source(reader, topic)
        extrinsics = Extrinsics(static_transforms(reader), settings)
        processor = FrameProcessor(settings, extrinsics)
        total = reader.topics[source.topic].msgcount
        keep_from = total // 2
        frames = FrameReader(reader, source, settings.detector["depth_stride"])
        records: list[dict[str, Any]] = []
        bad: list[BadFrame] = []
        snapshot, last = None, None
        started = time.perf_counter()
        fits = processor.fitted(frames)
        if overlap:  # the thread stops (and is joined) before the bag closes
            fits = stages.enter_context(Prefetcher(fits, name="replay-read-fit"))
        for item in tqdm(fits, total=total, unit="frame", disable=None if progress else True,
                         desc="replay", file=sys.stderr):
            if isinstance(item, BadFrame):
                if not bad:
                    print(f"{PROGRAM}: frame {item.index} skipped: {item.reason} (further bad "
                          f"frames are only counted)", file=sys.stderr)
                bad.append(item)
                continue
            record, result, step, matrix = processor.control(item)
            records.append(record)
            last = (item.frame, result, step, matrix)
            if snapshot is None and item.frame.index >= keep_from and result.status.has_lane:
                snapshot = _snapshot(*last)
        elapsed = time.perf_counter() - started
        stages.close()
        if snapshot is None and last is not None:
            snapshot = _snapshot(*last)
    if frames.read_error:
        print(f"{PROGRAM}: stopped reading at a damaged part of the bag: {frames.read_error}",
              file=sys.stderr)
    if not records:
        reason = bad[0].reason if bad else "no frames"
        raise InputError(f"no usable frame on {source.topic} ({len(bad)} bad: {reason})")
    matrix, origin = extrinsics.matrix(source.frame_id)
    summary = summarise(records, bad, elapsed, source, origin, frames.read_error)
    summary["camera_parameters"] = mount_parameters(matrix, is_optical_frame(source.frame_id))
    truth = read_ground_truth(resolve_bag(bag))
    if truth is not None:
        summary["ground_truth"] = compare_to_truth(records, truth)
    run = OfflineRun(source, records, summary, snapshot)
    if output is not None:
        run.files = write_outputs(run, Path(output), plots, settings)
    return run


def _snapshot(frame: Frame, result: RowFitResult, step, matrix: np.ndarray) -> Snapshot:
    points = transform_points(frame.points, result.levelling_matrix @ matrix)
    return Snapshot(frame.index, frame.stamp, points, result, step.trajectory if step else None)


def _statistics(values: list[float]) -> dict[str, float]:
    array = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    if array.size == 0:
        return {}
    return {"mean": float(array.mean()), "std": float(array.std()), "min": float(array.min()),
            "max": float(array.max()), "median": float(np.median(array)),
            "p95": float(np.percentile(array, 95))}


def _counts(values: list[str]) -> dict[str, int]:
    return dict(Counter(values))


def summarise(records: list[dict[str, Any]], bad: list[BadFrame], elapsed: float,
              source: CameraSource, extrinsics_origin: str,
              read_error: str | None) -> dict[str, Any]:
    statuses = _counts([r["status"] for r in records])
    fitted = sum(count for status, count in statuses.items()
                 if status in ("ok", "one_side_missing"))
    frame_ms = _statistics([r["frame_ms"] for r in records])
    stamps = [r["stamp"] for r in records]
    span = stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
    source_rate = (len(stamps) - 1) / span if span > 0 else None
    fps = len(records) / elapsed if elapsed > 0 else math.inf
    return {
        "topic": source.topic, "kind": source.kind, "layout": source.layout,
        "frame_id": source.frame_id, "extrinsics": extrinsics_origin,
        "frames": len(records), "bad_frames": len(bad),
        "bad_frame_reasons": _counts([b.reason for b in bad]),
        "read_error": read_error,
        "fit_success_rate": fitted / len(records),
        "status_counts": statuses,
        "nmpc_status_counts": _counts([r["nmpc_status"] for r in records]),
        "command_v": _statistics([r["v"] for r in records]),
        "command_omega": _statistics([r["omega"] for r in records]),
        "obstacle_points": _statistics([r["obstacle_count"] for r in records]),
        "ms_per_frame_median": frame_ms.get("median"), "ms_per_frame_p95": frame_ms.get("p95"),
        "ms_read_median": _statistics([r["read_ms"] for r in records]).get("median"),
        "ms_fit_median": _statistics([r["fit_ms"] for r in records]).get("median"),
        "ms_nmpc_median": _statistics([r["nmpc_ms"] for r in records]).get("median"),
        "frames_per_second": fps, "source_rate_hz": source_rate,
        "realtime_factor": fps / source_rate if source_rate else None,
        "wall_seconds": elapsed,
    }


# Outputs --------------------------------------------------------------------------------------
def write_outputs(run: OfflineRun, output: Path, plots: bool, settings: Settings) -> list[Path]:
    output.mkdir(parents=True, exist_ok=True)
    columns: list[str] = []
    for record in run.records:
        columns += [key for key in record if key not in columns]
    csv_path, json_path = output / "frames.csv", output / "frames.json"
    with csv_path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, restval="")
        writer.writeheader()
        for record in run.records:
            writer.writerow({k: "" if v is None else v for k, v in record.items()})
    json_path.write_text(json.dumps(run.records, indent=1, default=float))
    summary_path = output / "summary.json"
    summary_path.write_text(json.dumps(run.summary, indent=2, default=float))
    parameters_path = output / "camera_parameters.yaml"
    parameters_path.write_text(
        "# camera_* of the replayed stream (from " + run.summary["extrinsics"] + ")\n"
        + yaml.safe_dump({"/**": {"ros__parameters": run.summary["camera_parameters"]}}))
    files = [csv_path, json_path, summary_path, parameters_path]
    if plots:
        from vineyard_nav.tools import replay_plots

        title = f"{run.source.topic} ({run.source.layout})"
        files.append(replay_plots.plot_timeline(output / "timeline.png", run.records, title))
        if run.snapshot is not None:
            from vineyard_nav.nodes.row_detector import fitter_config

            files.append(replay_plots.plot_top_view(
                output / "top_view.png", run.snapshot, fitter_config(settings.detector),
                title))
    return files


def format_summary(run: OfflineRun) -> str:
    s = run.summary
    lines = [
        f"{s['frames']} frames from {s['topic']} ({s['layout']}), {s['bad_frames']} bad, "
        f"extrinsics from {s['extrinsics']}",
        f"fit success {100 * s['fit_success_rate']:.0f} %  statuses {s['status_counts']}",
        f"command v mean {s['command_v'].get('mean', 0):.3f} m/s, omega mean "
        f"{s['command_omega'].get('mean', 0):+.3f} std {s['command_omega'].get('std', 0):.3f}"
        " rad/s",
        f"{s['ms_per_frame_median']:.1f} ms per frame median, p95 {s['ms_per_frame_p95']:.1f};"
        f" {s['frames_per_second']:.1f} frames/s",
    ]
    truth = s.get("ground_truth")
    if truth and truth["frames_compared"]:
        lines.append(
            f"vs ground truth ({truth['frames_compared']} frames): intercept error median "
            f"L {truth['left_intercept_error_median']:.3f} R "
            f"{truth['right_intercept_error_median']:.3f} m, angle L "
            f"{truth['left_angle_deg_error_median']:.2f} R "
            f"{truth['right_angle_deg_error_median']:.2f} deg")
    lines += [f"wrote {path}" for path in run.files]
    return "\n".join(lines)


# Info -----------------------------------------------------------------------------------------
def describe_bag(bag: Path) -> str:
    directory = resolve_bag(bag)
    with open_bag(bag) as reader:
        summaries = topic_summaries(reader)
        size = sum(item.stat().st_size for item in directory.iterdir() if item.is_file())
        count = reader.message_count
        duration = reader.duration * 1e-9 if count else 0.0
        lines = [f"bag: {directory} ({storage_of(directory)}, {size / 1e6:.2f} MB)",
                 f"messages: {count}, duration {duration:.3f} s"]
        width = max([len(s.name) for s in summaries] + [5])
        type_width = max([len(s.msgtype) for s in summaries] + [4])
        lines.append(f"{'topic':<{width}}  {'type':<{type_width}}  {'count':>6}  rate")
        for item in summaries:
            rate = (item.count - 1) / duration if duration > 0 and item.count > 1 else 0.0
            lines.append(f"{item.name:<{width}}  {item.msgtype:<{type_width}}  "
                         f"{item.count:>6}  {rate:.1f} Hz")
        if count == 0:
            raise InputError(f"the bag {bag} is empty (no messages)")
        try:
            source = find_camera_source(reader)
            lines.append(f"camera: {source.describe()}")
            matrix = chain_to_base(static_transforms(reader), "base_link", source.frame_id)
            if matrix is not None:
                mount = mount_parameters(matrix, is_optical_frame(source.frame_id))
                lines.append("extrinsics from /tf_static: " + ", ".join(
                    f"{k}={v:g}" for k, v in mount.items()))
            else:
                lines.append("extrinsics: no /tf_static chain to base_link; give --params")
        except InputError as error:
            lines.append(f"camera: none usable ({error})")
    return "\n".join(lines)


# Publish --------------------------------------------------------------------------------------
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
                  f"{', looping' if options.loop else ''}{stamps}", file=sys.stderr, flush=True)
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


# Bench ----------------------------------------------------------------------------------------
BENCH_RESOLUTIONS = ((424, 240), (848, 480))


def bench_replay(quick: bool = False, bags: list[Path] | None = None,
                 resolutions: tuple[tuple[int, int], ...] = BENCH_RESOLUTIONS,
                 frames: int | None = None) -> dict[str, Any]:
    """Offline frames per second on RealSense-cloud bags recorded here (uncompressed, so the
    figure is the pipeline's, not zstd's), plus any given bags."""
    from vineyard_nav.tools.record import RecordOptions, record

    frames = frames or (8 if quick else 30)
    rows = []
    with tempfile.TemporaryDirectory(prefix="replay_bench_") as directory:
        for width, height in resolutions:
            path = Path(directory) / f"cloud_{width}x{height}"
            record(RecordOptions(frames=frames, output=path, resolution=(width, height),
                                 compress=False))
            rows.append(_bench_row(f"{width}x{height}", path))
        for bag in bags or []:
            rows.append(_bench_row(Path(bag).name, Path(bag)))
    return {"camera_rate_hz": CAMERA_RATE, "target_realtime": 2.0, "rows": rows}


def _bench_row(name: str, path: Path) -> dict[str, Any]:
    run = run_offline(path, plots=False, progress=False)
    s = run.summary
    points = _statistics([r["points"] for r in run.records]).get("median", 0.0)
    return {"bag": name, "frames": s["frames"], "points": int(points),
            "read_ms": s["ms_read_median"], "fit_ms": s["ms_fit_median"],
            "nmpc_ms": s["ms_nmpc_median"], "frame_ms_median": s["ms_per_frame_median"],
            "frame_ms_p95": s["ms_per_frame_p95"], "fps": s["frames_per_second"],
            "realtime": s["frames_per_second"] / CAMERA_RATE}


def format_bench(result: dict[str, Any]) -> str:
    header = (f"{'bag':<12} {'frames':>6} {'points':>7} {'read':>6} {'fit':>6} {'nmpc':>6} "
              f"{'median':>7} {'p95':>6} {'fps':>6} {'x 30 Hz':>8}")
    lines = [header, "-" * len(header)]
    for row in result["rows"]:
        lines.append(
            f"{row['bag']:<12} {row['frames']:>6} {row['points']:>7} {row['read_ms']:>6.1f} "
            f"{row['fit_ms']:>6.1f} {row['nmpc_ms']:>6.1f} {row['frame_ms_median']:>7.1f} "
            f"{row['frame_ms_p95']:>6.1f} {row['fps']:>6.1f} {row['realtime']:>7.2f}x")
    lines.append(f"times in ms per frame (medians); read + fit run in a thread beside the "
                 f"nmpc, so their sum (median) exceeds 1000 / fps; fps over the whole loop "
                 f"including bag reading; target >= {result['target_realtime']:g}x real time at "
                 f"848x480")
    return "\n".join(lines)


# Command line ---------------------------------------------------------------------------------
def main(arguments: argparse.Namespace) -> int:
    try:
        if arguments.bench:
            given = [arguments.bag] if arguments.bag is not None else []
            print(format_bench(bench_replay(quick=False, bags=given)))
            return 0
        if arguments.bag is None:
            raise InputError("give a bag (or --bench)")
        if arguments.info:
            print(describe_bag(arguments.bag))
            return 0
        if arguments.offline:
            run = run_offline(arguments.bag, arguments.topic, arguments.params,
                              arguments.output)
            print(format_summary(run))
            return 0
        options = PublishOptions(arguments.topic, arguments.rate, arguments.loop,
                                 arguments.restamp, getattr(arguments, "wait", 2.0))
        return publish(arguments.bag, options)
    except InputError as error:
        print(f"{PROGRAM}: {error}", file=sys.stderr)
        return 2
