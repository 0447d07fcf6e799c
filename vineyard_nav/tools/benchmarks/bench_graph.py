"""`vineyard-nav bench graph`: the D455's default stream through the live node graph.

The offline replay bench times the core alone; this one adds what a rover adds: DDS
transport of 848x480 frames at 30 Hz, deserialisation in every subscriber (the row detector
and the supervisor's collision guard both read the camera; the target detector reads the
cloud), the executors, and six processes sharing the CPU. Frames are rendered from the
simulator into bags in a temporary directory, loaded into memory, and published at the
stream's rate with their stamps set to the publication time (the header stamp sits at a
fixed offset of the CDR, so restamping costs nothing). The 424x240 cloud at 15 Hz, the
configuration the package is tuned on, is the same-run baseline.
"""

from __future__ import annotations

import os
import random
import struct
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from vineyard_nav.tools.benchmarks.frame_costs import bench_frame_costs, format_frame_costs
from vineyard_nav.tools.benchmarks.recorded_frames import RecordedFrame, load_frames

STAMP_OFFSET = 4  # after the CDR encapsulation header: Header.stamp (int32 sec, uint32 nsec)


@dataclass(frozen=True)
class GraphCase:
    """One camera stream: how it is published and at which resolution and rate."""

    name: str
    stream: str  # "cloud" (PointCloud2) or "depth" (Image + CameraInfo)
    width: int
    height: int
    rate: float
    frames_per_second_target: float | None = None
    p95_target_ms: float | None = None
    # The nodes' depth_stride: every n-th pixel of each row and column; 0, their default,
    # derives it from the resolution (2 for the row detector, 3 for the guard at 848x480).
    depth_stride: int = 0


CASES = (
    GraphCase("cloud 424x240 15 Hz (baseline)", "cloud", 424, 240, 15.0),
    GraphCase("cloud 848x480 30 Hz", "cloud", 848, 480, 30.0, 25.0, 50.0),
    GraphCase("depth 848x480 30 Hz", "depth", 848, 480, 30.0, 29.0, 33.0),
    # The same stream decoded whole by both nodes: what the derived stride saves.
    GraphCase("depth 848x480 30 Hz stride 1", "depth", 848, 480, 30.0, None, None, 1),
)
# The nodes that publish diagnostics (the others are only looked for in the graph).
DIAGNOSED_NODES = ("row_detector", "nmpc_controller", "supervisor")
# What each node reads the stream as: the row detector and the guard follow the case.
NODE_INPUTS = ("row_detector", "supervisor")


def record_stream(case: GraphCase, directory: Path, frames: int) -> Path:
    """The case's stream rendered from the simulator's straight row, uncompressed."""
    from vineyard_nav.tools.bags.record import RecordOptions, record

    path = directory / f"{case.stream}_{case.width}x{case.height}"
    record(RecordOptions(frames=frames, output=path, streams=(case.stream,),
                         resolution=(case.width, case.height), rate=case.rate,
                         compress=False))
    return path


def _restamp(data: bytearray, nanoseconds: int) -> bytearray:
    seconds, remainder = divmod(nanoseconds, 10**9)
    struct.pack_into("<iI", data, STAMP_OFFSET, seconds, remainder)
    return data


def _parameters(case: GraphCase) -> dict[str, dict[str, Any]]:
    reading = {"input": case.stream, "depth_stride": case.depth_stride}
    return {f"/**/{node}": dict(reading) for node in NODE_INPUTS}


def _cpu_seconds(pids: dict[str, int]) -> dict[str, float]:
    import psutil

    seconds = {}
    for name, pid in pids.items():
        try:
            times = psutil.Process(pid).cpu_times()
            seconds[name] = times.user + times.system
        except psutil.Error:
            seconds[name] = float("nan")
    return seconds


def _number(values: dict[str, str], key: str) -> float:
    try:
        return float(values.get(key, "nan"))
    except ValueError:
        return float("nan")


class _Listener:
    """Diagnostics of every node and the commands the graph sends, in this process."""

    def __init__(self, context) -> None:
        from geometry_msgs.msg import Twist, TwistStamped

        from vineyard_nav.ros.node_tools import command_qos
        from vineyard_nav.tools.evaluation.monitor import GraphMonitor

        self.monitor = GraphMonitor(context=context)
        self.counts = {"nmpc": 0, "supervisor": 0}
        self.monitor.create_subscription(TwistStamped, "nmpc/cmd_vel",
                                         lambda _: self._count("nmpc"), command_qos())
        self.monitor.create_subscription(Twist, "/cmd_vel",
                                         lambda _: self._count("supervisor"), 10)

    def _count(self, name: str) -> None:
        self.counts[name] += 1


def run_case(case: GraphCase, frames: list[RecordedFrame], types: dict[str, str], duration: float,
             directory: Path, startup_timeout: float = 90.0) -> dict[str, Any]:
    """Start the six nodes, play the frames in a loop for `duration` s, read the figures."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from vineyard_nav.paths import FASTDDS_PROFILE_VARIABLE, config_file, dds_environment
    from vineyard_nav.tools.bringup import NAVIGATION_NODES, NodeGraph
    from vineyard_nav.tools.evaluation.closed_loop import write_parameters
    from vineyard_nav.tools.replay.publish import _message_class

    domain = int(os.environ.get("ROS_DOMAIN_ID") or random.randint(1, 200))
    environment = {**os.environ, "ROS_DOMAIN_ID": str(domain),
                   "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "OMP_NUM_THREADS": "1"}
    profile = dds_environment().get(FASTDDS_PROFILE_VARIABLE)
    if profile:  # the same large shared-memory segments as the node processes
        os.environ[FASTDDS_PROFILE_VARIABLE] = profile
    label = f"{case.stream}_{case.width}_{case.depth_stride}"
    overrides = write_parameters(directory / f"{label}.yaml", _parameters(case))
    graph = NodeGraph(params_files=[config_file("sim"), overrides], nodes=NAVIGATION_NODES,
                      log_directory=directory / f"logs_{label}",
                      environment=environment)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    executor = SingleThreadedExecutor(context=context)
    stop = threading.Event()
    try:
        graph.start()
        listener = _Listener(context)
        executor.add_node(listener.monitor)
        spinner = threading.Thread(target=_spin, args=(executor, stop), daemon=True)
        spinner.start()
        node = rclpy.create_node("bench_camera", context=context)
        reliable = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
        publishers = {topic: node.create_publisher(_message_class(msgtype), topic, reliable)
                      for topic, msgtype in types.items()}
        _wait_ready(listener, publishers, graph, startup_timeout)
        before = _snapshot(listener, graph)
        published, skipped = _play(frames, publishers, case.rate, duration)
        played = time.monotonic() - before["time"]
        after = _snapshot(listener, graph)
        time.sleep(1.3)  # one more diagnostics period so the last frames are counted
        diagnostics = {name: dict(values) for name, values in
                       listener.monitor.diagnostics.items()}
        counts = dict(listener.counts)
        node.destroy_node()
    finally:
        stop.set()
        graph.stop()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    return _report(case, published, skipped, played, before, after, counts, diagnostics)


def _spin(executor, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            executor.spin_once(timeout_sec=0.05)
        except Exception:  # the context shut down under the spin: the case is over
            return


def _wait_ready(listener: _Listener, publishers: dict[str, Any], graph,
                timeout: float) -> None:
    """Every node is in the graph, those with diagnostics report them (the NMPC after its
    warm-up solves), and the camera's subscribers have matched: reliable but volatile
    frames sent before that are lost."""
    from vineyard_nav.tools.bringup import NAVIGATION_NODES

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        reporting = set(DIAGNOSED_NODES) <= set(listener.monitor.diagnostics)
        ready = reporting and set(NAVIGATION_NODES) <= set(listener.monitor.get_node_names())
        matched = all(p.get_subscription_count() for p in publishers.values())
        if ready and matched:
            time.sleep(1.1)  # a fresh diagnostics period: the counters before any frame
            return
        if graph.watch() or graph.refused_parameters():
            raise RuntimeError("a node of the graph exited before the bench started")
        time.sleep(0.1)
    raise RuntimeError(f"the node graph was not ready within {timeout:.0f} s")


def _snapshot(listener: _Listener, graph) -> dict[str, Any]:
    from vineyard_nav.tools.bringup import NAVIGATION_NODES

    pids = {name: graph.pid(name) for name in NAVIGATION_NODES}
    pids["bench_camera"] = os.getpid()
    detector = listener.monitor.diagnostics.get("row_detector", {})
    return {"time": time.monotonic(), "cpu": _cpu_seconds(pids),
            "commands": dict(listener.counts),
            "frames": _number(detector, "frames"), "rejected": _number(detector, "rejected")}


def _play(frames: list[RecordedFrame], publishers: dict[str, Any], rate: float,
          duration: float) -> tuple[int, int]:
    """Publish the frames in a loop at `rate`; (frames published, ticks skipped).

    A tick the publisher reaches more than a period late is skipped, as a driver drops a
    frame it could not hand over in time: catching up would send bursts no camera sends.
    """
    period = 1.0 / rate
    start = time.monotonic()
    published = skipped = tick = 0
    while (due := start + tick * period) < start + duration:
        remaining = due - time.monotonic()
        if remaining > 0.0:
            time.sleep(remaining)
        elif remaining < -period:
            skipped += 1
            tick += 1
            continue
        stamp = time.time_ns()
        for topic, data in frames[published % len(frames)].messages:
            publishers[topic].publish(bytes(_restamp(data, stamp)))
        published += 1
        tick += 1
    return published, skipped


def _report(case: GraphCase, published: int, skipped: int, played: float, before, after,
            counts: dict[str, int], diagnostics: dict[str, dict[str, str]]) -> dict[str, Any]:
    detector = diagnostics.get("row_detector", {})
    supervisor = diagnostics.get("supervisor", {})
    nmpc = diagnostics.get("nmpc_controller", {})
    processed = _number(detector, "frames") - before["frames"]
    rejected = _number(detector, "rejected") - before["rejected"]
    cpu = {name: 100.0 * (after["cpu"][name] - before["cpu"][name]) / played
           for name in before["cpu"]}
    stages = {key[len("stage_"):-len("_ms")]: _number(detector, key)
              for key in detector if key.startswith("stage_")}
    row = {
        "case": case.name, "stream": case.stream, "width": case.width, "height": case.height,
        "rate_hz": case.rate, "depth_stride": case.depth_stride, "seconds": played,
        "frames_published": published,
        # Dropped at the source: the publisher (this process) reached the tick too late.
        "frames_skipped_by_publisher": skipped, "frames_processed": processed,
        "frames_per_second": processed / played,
        "frames_rejected": rejected,
        # Published but neither fitted nor refused: lost in the subscriber's keep-last queue
        # (depth 2) while the executor was busy with the previous frame.
        "frames_dropped_in_transport": published - processed - rejected,
        "nmpc_commands_per_second": (counts["nmpc"] - before["commands"]["nmpc"]) / played,
        "supervisor_commands_per_second": (
            (counts["supervisor"] - before["commands"]["supervisor"]) / played),
        "pipeline_latency_median_ms": _number(supervisor, "pipeline_latency_median_ms"),
        "pipeline_latency_p95_ms": _number(supervisor, "pipeline_latency_p95_ms"),
        "transport_median_ms": _number(detector, "transport_median_ms"),
        "transport_p95_ms": _number(detector, "transport_p95_ms"),
        "fit_median_ms": _number(detector, "fit_median_ms"),
        "fit_p95_ms": _number(detector, "fit_p95_ms"),
        "nmpc_solve_p95_ms": _number(nmpc, "solve_p95_ms"),
        "stage_ms": stages, "cpu_percent": cpu,
        "targets": {"frames_per_second": case.frames_per_second_target,
                    "pipeline_latency_p95_ms": case.p95_target_ms},
    }
    row["meets_targets"] = _meets(row)
    return row


def _meets(row: dict[str, Any]) -> bool | None:
    targets = row["targets"]
    if targets["frames_per_second"] is None:
        return None
    return bool(row["frames_per_second"] >= targets["frames_per_second"]
                and row["pipeline_latency_p95_ms"] <= targets["pipeline_latency_p95_ms"])


def bench_graph(quick: bool = False, cases: tuple[GraphCase, ...] = CASES,
                duration: float | None = None) -> dict[str, Any]:
    """Every case through its own fresh node graph; the bags live in a temporary directory."""
    import psutil

    duration = duration or (3.0 if quick else 15.0)
    frames = 6 if quick else 30
    rows = []
    load = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="graph_bench_") as name:
        directory = Path(name)
        recorded: dict[tuple[str, int, int, float], Path] = {}
        with tqdm(cases, desc="bench graph", unit="case") as bar:
            for case in bar:
                bar.set_postfix_str(f"recording {case.name}")
                key = (case.stream, case.width, case.height, case.rate)
                if key not in recorded:  # a stride reads the same stream differently
                    recorded[key] = record_stream(case, directory, frames)
                loaded, types = load_frames(recorded[key])
                bar.set_postfix_str(f"playing {case.name}")
                rows.append(run_case(case, loaded, types, duration, directory))
        load_after = list(os.getloadavg())
        costs = bench_frame_costs(cases, directory, recorded)
    return {"duration_s": duration, "recorded_frames": frames, "cpu_count": psutil.cpu_count(),
            "load_average_before": list(load), "load_average_after": load_after,
            "rows": rows, "frame_costs": costs}


def format_graph(result: dict[str, Any]) -> str:
    header = (f"{'case':<29} {'pub':>5} {'skip':>5} {'fit':>5} {'fps':>5} {'drop':>5} {'rej':>4} "
              f"{'cmd/s':>6} {'med':>6} {'p95':>6} {'trans':>6} {'fit95':>6} {'target':>7}")
    lines = [header, "-" * len(header)]
    for row in result["rows"]:
        met = {None: "-", True: "met", False: "MISSED"}[row["meets_targets"]]
        lines.append(
            f"{row['case']:<29} {row['frames_published']:>5} "
            f"{row['frames_skipped_by_publisher']:>5} {row['frames_processed']:>5.0f} "
            f"{row['frames_per_second']:>5.1f} {row['frames_dropped_in_transport']:>5.0f} "
            f"{row['frames_rejected']:>4.0f} {row['nmpc_commands_per_second']:>6.1f} "
            f"{row['pipeline_latency_median_ms']:>6.1f} {row['pipeline_latency_p95_ms']:>6.1f} "
            f"{row['transport_p95_ms']:>6.1f} {row['fit_p95_ms']:>6.1f} {met:>7}")
    lines.append("CPU per node [% of one core]:")
    for row in result["rows"]:
        cpu = ", ".join(f"{name} {value:.0f}" for name, value in row["cpu_percent"].items())
        lines.append(f"  {row['case']}: {cpu}")
    load_before, load_after = result["load_average_before"], result["load_average_after"]
    lines.append(
        f"{result['duration_s']:g} s per case on {result['cpu_count']} cores, load average "
        f"{load_before[0]:.1f} before, {load_after[0]:.1f} after; med / p95: cloud publication "
        f"to command [ms] (supervisor); trans: publication to the row detector's callback "
        f"[ms], queueing included; skip: ticks the publisher missed; drop: published, neither "
        f"fitted nor refused (lost from the depth-2 queue); targets: depth >= 29 fps and p95 "
        f"<= 33 ms, cloud >= 25 fps and p95 <= 50 ms at 848x480 30 Hz")
    if result.get("frame_costs"):
        lines += ["", "Where a frame's CPU goes (the same frames, no DDS):",
                  format_frame_costs(result["frame_costs"])]
    return "\n".join(lines)
