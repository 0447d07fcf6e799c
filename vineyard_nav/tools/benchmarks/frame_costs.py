"""Where a frame's CPU goes, node by node: deserialisation, decode, the guard, the fit.

`vineyard-nav bench graph` measures the live graph, whose figures on a shared machine are
mostly queueing behind other processes. This measures the work itself: each stream's
recorded frames are taken as rclpy takes them for every subscriber (a cloud as its CDR
bytes, which SensorInput reads in place; an image deserialised), then handed to the
nodes' real SensorInput (the row detector's and the collision guard's, each with its own
pixel stride) and on to the guard's observe and the fitter, and the fitted row to the
NMPC's RowFollower (one solve per frame, as the node solves a frame it admits), on this
thread's CPU clock, so another process's load lengthens the wall time but not the figure.
The transport and the executors' queueing stay the live bench's to report.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from vineyard_nav.tools.benchmarks.recorded_frames import load_frames

REPEATS = 3  # passes over the recorded frames; the median per frame is reported


def _cpu_ms(action: Callable[[], Any]) -> tuple[float, Any]:
    start = time.thread_time_ns()
    result = action()
    return (time.thread_time_ns() - start) * 1e-6, result


def _node_values(node: str, specs, stream: str) -> dict[str, Any]:
    from vineyard_nav.paths import config_file
    from vineyard_nav.tools.replay.settings import node_values

    values = node_values(specs, config_file("sim"), node)
    values["input"] = stream
    return values


class _Reader:
    """One node's SensorInput on a real rclpy node; the frame it decodes is kept."""

    def __init__(self, node, values: dict[str, Any], colour: bool, budget: int) -> None:
        from vineyard_nav.ros.sensor_input import SensorInput

        self.frame = None
        self.input = SensorInput(node, values, self._keep, self._refuse, colour=colour,
                                 budget=budget)

    def _keep(self, frame) -> None:
        self.frame = frame

    def _refuse(self, header, reason: str) -> None:
        raise RuntimeError(f"the bench frame was refused: {reason}")

    def read(self, messages: dict[str, Any]):
        """Decode one frame (CameraInfo first for a depth image); its decode time [ms]."""
        self.frame = None
        for topic, message in messages.items():
            if topic.endswith("camera_info"):
                self.input._on_camera_info(message)
        image = next(m for t, m in messages.items() if not t.endswith("camera_info"))
        callback = self.input._on_cloud if self.input.kind == "cloud" else self.input._on_depth
        elapsed, _ = _cpu_ms(lambda: callback(image, {}))
        return elapsed, self.frame


def frame_costs(case, frames: list, types: dict[str, str]) -> dict[str, float]:
    """Median CPU milliseconds per frame of each stage for one GraphCase's frames."""
    import rclpy
    from rclpy.context import Context
    from rclpy.serialization import deserialize_message

    from vineyard_nav.core.control_pacing import ControlPacing
    from vineyard_nav.core.geometry import Lane
    from vineyard_nav.core.pixel_stride import FITTER_PIXELS
    from vineyard_nav.core.row_following import RowFollower, RowFrameInput
    from vineyard_nav.nodes import nmpc_controller, row_detector, supervisor
    from vineyard_nav.parameters import camera_mount
    from vineyard_nav.supervision.parameter_groups import GUARD_PREFIX, collision_guard
    from vineyard_nav.tools.bags.cloud_cdr import POINTCLOUD2
    from vineyard_nav.tools.replay.publish import _message_class

    classes = {topic: _message_class(msgtype) for topic, msgtype in types.items()}
    guard_values = _node_values("supervisor", supervisor.SPECS, case.stream)
    detector_values = _node_values("row_detector", row_detector.SPECS, case.stream)
    for values in (guard_values, detector_values):
        values["depth_stride"] = case.depth_stride
    nmpc_values = _node_values("nmpc_controller", nmpc_controller.SPECS, case.stream)
    follower = RowFollower(nmpc_controller.nmpc_config(nmpc_values),
                           nmpc_controller.tracker_config(nmpc_values))
    # The solves a second the node makes of this stream: its control rate caps the camera's.
    pacing = ControlPacing(nmpc_values["control_rate"])
    solves = sum(pacing.admit(index / case.rate) for index in range(int(10 * case.rate))) / 10
    context = Context()
    rclpy.init(context=context)
    times: dict[str, list[float]] = {}
    try:
        node = rclpy.create_node("frame_costs", context=context)
        guard = collision_guard(guard_values)
        guard_reader = _Reader(node, guard_values,
                               guard_values[GUARD_PREFIX + "traversable_vegetation"],
                               guard.config.max_points)
        fitter = row_detector.row_fitter(detector_values)
        detector_reader = _Reader(node, detector_values,
                                  detector_values["traversable_vegetation"],
                                  FITTER_PIXELS)
        matrix = camera_mount(guard_values).matrix(optical=True)
        for repeat in range(REPEATS):
            for index, frame in enumerate(frames):
                messages = {}
                deserialise = 0.0
                for topic, raw in frame.messages:
                    take = (bytes if types[topic] == POINTCLOUD2 else
                            lambda raw, topic=topic: deserialize_message(bytes(raw),
                                                                         classes[topic]))
                    elapsed, messages[topic] = _cpu_ms(lambda raw=raw, take=take: take(raw))
                    deserialise += elapsed
                stamp = 0.1 * (repeat * len(frames) + index)
                guard_decode, view = guard_reader.read(messages)
                observe, _ = _cpu_ms(lambda view=view, stamp=stamp: guard.observe(
                    view.points, matrix, stamp, view.colours, view.pixels, None))
                detector_decode, seen = detector_reader.read(messages)
                fit, row = _cpu_ms(lambda seen=seen: fitter.fit_camera(
                    seen.points, matrix, seen.colours, seen.pixels))
                if row.lane is not None and row.left_border and row.right_border:
                    frame = RowFrameInput(row.lane, Lane(row.left_border, row.right_border),
                                          row.obstacle_points[:, :2], stamp)
                    solve, result = _cpu_ms(lambda frame=frame, stamp=stamp: follower.step(
                        frame, stamp))
                    follower.note_applied(stamp, *result.command)  # as if the rover drove it
                    times.setdefault("nmpc", []).append(solve)
                for name, value in (("deserialise", deserialise),
                                    ("guard_decode", guard_decode), ("guard_observe", observe),
                                    ("detector_decode", detector_decode), ("fit", fit),
                                    ("guard_points", float(len(view.points))),
                                    ("detector_points", float(len(seen.points)))):
                    times.setdefault(name, []).append(value)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    costs = {name: statistics.median(values) for name, values in times.items()}
    costs.setdefault("nmpc", float("nan"))
    costs["nmpc_solves_per_second"] = solves
    return costs


def bench_frame_costs(cases, directory: Path, recorded: dict) -> list[dict[str, Any]]:
    """Each case's costs; `recorded` maps (stream, width, height, rate) to its bag."""
    rows = []
    for case in cases:
        frames, types = load_frames(recorded[(case.stream, case.width, case.height, case.rate)])
        costs = frame_costs(case, frames, types)
        # One subscriber's deserialisation: the guard and the detector each pay it (and the
        # target detector for the cloud).
        guard = costs["deserialise"] + costs["guard_decode"] + costs["guard_observe"]
        detector = costs["deserialise"] + costs["detector_decode"] + costs["fit"]
        rows.append({"case": case.name, **costs, "guard_ms": guard, "detector_ms": detector,
                     "guard_core_percent": 0.1 * guard * case.rate,
                     "detector_core_percent": 0.1 * detector * case.rate,
                     "nmpc_core_percent": 0.1 * costs["nmpc"] * costs["nmpc_solves_per_second"]})
    return rows


def format_frame_costs(rows: list[dict[str, Any]]) -> str:
    header = (f"{'case':<29} {'deser':>6} {'g.dec':>6} {'g.obs':>6} {'g.pts':>6} "
              f"{'d.dec':>6} {'fit':>6} {'d.pts':>6} {'guard':>6} {'det.':>6} "
              f"{'nmpc':>6} {'g.%':>5} {'d.%':>5} {'n.%':>5}")
    lines = [header, "-" * len(header)]
    for row in rows:
        lines.append(
            f"{row['case']:<29} {row['deserialise']:>6.2f} {row['guard_decode']:>6.2f} "
            f"{row['guard_observe']:>6.2f} {row['guard_points']:>6.0f} "
            f"{row['detector_decode']:>6.2f} {row['fit']:>6.2f} {row['detector_points']:>6.0f} "
            f"{row['guard_ms']:>6.2f} {row['detector_ms']:>6.2f} {row['nmpc']:>6.2f} "
            f"{row['guard_core_percent']:>5.0f} {row['detector_core_percent']:>5.0f} "
            f"{row['nmpc_core_percent']:>5.0f}")
    lines.append("CPU ms per frame on this thread's clock (medians): deser: one subscriber's "
                 "take (a cloud's CDR bytes copied, an image deserialised); g.: the collision "
                 "guard's decode, observe and points; d.: the row detector's decode, fit "
                 "(fit_camera) and points; guard / det.: each node's sum; nmpc: one "
                 "RowFollower step on the frame's fit; %: of one core at the stream's rate "
                 "(every frame observed; the guard's 15 Hz while nothing is near halves its "
                 "share at 30 Hz), the NMPC's at the solves its control_rate admits")
    return "\n".join(lines)
