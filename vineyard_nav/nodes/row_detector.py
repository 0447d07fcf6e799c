"""row_detector: camera cloud (or depth image) in, lane borders and obstacle points out.

Publishes, all stamped with the source frame's stamp in base_link:
  row/lane       geometry_msgs/PolygonStamped  lane after safety margin and lane choice
  row/borders    geometry_msgs/PolygonStamped  fitted inner row borders (also when perpendicular)
  row/obstacles  sensor_msgs/PointCloud2       points inside the row that are not a border,
                                               plus those remembered in the camera's blind zone
  row/status     std_msgs/String               ok, empty_view, no_row, near_perpendicular, ...
  row/markers    visualization_msgs/MarkerArray
  row/frame_arrival  sensor_msgs/TimeReference  when each accepted frame was published by
                                               its driver (header stamp: the DDS source
                                               timestamp, else its arrival) for its stamp
                                               (time_ref): the supervisor's cloud-to-command
                                               latency starts here
  diagnostics    diagnostic_msgs/DiagnosticArray (1 Hz)
Subscribes, besides the sensor: supervisor/command (the rover's motion, for the obstacle
memory) and supervisor/progress (the mission's phase: the fitter remembers a row's width only
in a row, and forgets it at each headland turn).
An empty polygon means "no row": downstream nodes stop rather than guess.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped, TwistStamped
from rclpy.time import Time
from sensor_msgs.msg import PointCloud2, TimeReference
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from vineyard_nav.core.geometry import Lane, LaneMode, RowStatus
from vineyard_nav.core.headland import HeadlandPhase
from vineyard_nav.core.obstacle_evidence import ObstacleEvidence, ObstacleEvidenceConfig
from vineyard_nav.core.obstacle_memory import ObstacleMemory, ObstacleMemoryConfig
from vineyard_nav.core.row_fitting import (
    RowFitResult,
    RowFitter,
    RowFitterConfig,
)
from vineyard_nav.core.sensor_model import SensorModel, SensorModelConfig
from vineyard_nav.core.transforms import (
    OPTICAL_TO_BODY,
    is_optical_frame,
    transform_points,
)
from vineyard_nav.core.visibility import VisibilityConfig
from vineyard_nav.parameters import (
    CAMERA,
    MOTION,
    ROBOT,
    ParameterSpec,
    build_config,
    camera_mount,
    dataclass_specs,
    odometer,
)
from vineyard_nav.ros.diagnostics import RollingTimes, diagnostic_array
from vineyard_nav.ros.extrinsics import SensorExtrinsics, body_matrix
from vineyard_nav.ros.markers import row_markers
from vineyard_nav.ros.messages import lane_to_polygon, make_header, points_to_cloud
from vineyard_nav.ros.node_tools import (
    QOS,
    GraphNode,
    applied_command,
    command_qos,
    latched_qos,
    run_node,
    stamp_seconds,
    subscribe_odometry,
)
from vineyard_nav.ros.parameters import ParameterSet
from vineyard_nav.ros.sensor_input import SENSOR_INPUT, SensorFrame, SensorInput

SHARED = {"safety_margin", "lane_mode"}
FITTER = dataclass_specs(RowFitterConfig, skip=SHARED)
MEMORY_PREFIX = "obstacle_memory_"
MEMORY = dataclass_specs(ObstacleMemoryConfig, prefix=MEMORY_PREFIX)
EVIDENCE_PREFIX = "obstacle_evidence_"
EVIDENCE = dataclass_specs(ObstacleEvidenceConfig, prefix=EVIDENCE_PREFIX)
NODE = (
    ParameterSpec("max_frame_age", 1.0,
                  "Frames stamped further than this from now [s] are refused; 0 disables "
                  "(for bags replayed without re-stamping).", 0.0, 3600.0),
)
SENSOR_PREFIX, VIEW_PREFIX = "sensor_", "view_"  # shared with the supervisor's guard
SENSOR = dataclass_specs(SensorModelConfig, prefix=SENSOR_PREFIX)
VIEW = dataclass_specs(VisibilityConfig, prefix=VIEW_PREFIX)
SPECS = (*ROBOT, *MOTION, *CAMERA, *QOS, *SENSOR_INPUT, *FITTER, *MEMORY, *EVIDENCE, *SENSOR,
         *VIEW, *NODE)


def fitter_config(values: dict[str, Any]) -> RowFitterConfig:
    """The fitter's config from node parameters; raises ValueError with the reason."""
    return build_config(RowFitterConfig, values, overrides={
        "safety_margin": float(values["safety_margin"]),
        "lane_mode": LaneMode(values["lane_mode"])})


def memory_config(values: dict[str, Any]) -> ObstacleMemoryConfig:
    return build_config(ObstacleMemoryConfig, values, prefix=MEMORY_PREFIX)


def evidence_config(values: dict[str, Any]) -> ObstacleEvidenceConfig:
    return build_config(ObstacleEvidenceConfig, values, prefix=EVIDENCE_PREFIX)


def _validate(values: dict[str, Any]) -> None:
    fitter_config(values)
    memory_config(values)
    evidence_config(values)
    build_config(SensorModelConfig, values, prefix=SENSOR_PREFIX)
    build_config(VisibilityConfig, values, prefix=VIEW_PREFIX)


def progress_in_row(text: str) -> bool | None:
    """Whether supervisor/progress's JSON puts the rover in a row (phase in_row) rather
    than in a headland turn; None for a message without a phase."""
    try:
        phase = json.loads(text).get("phase")
    except (ValueError, AttributeError):
        return None
    if not isinstance(phase, str):
        return None
    return phase == HeadlandPhase.IN_ROW.value


def row_fitter(values: dict[str, Any], body: np.ndarray | None = None) -> RowFitter:
    """The fitter with the sensor's geometry, so a blind view is told from an empty one;
    body is the sensor's body-frame pose (from tf2), else the camera_* mount's."""
    if body is None:
        body = camera_mount(values).matrix(optical=False)
    sensor = SensorModel(build_config(SensorModelConfig, values, prefix=SENSOR_PREFIX), body)
    return RowFitter(fitter_config(values), sensor,
                     build_config(VisibilityConfig, values, prefix=VIEW_PREFIX))


class RowDetector(GraphNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("row_detector", **node_options)
        self.parameters = ParameterSet(self, SPECS, _validate)
        self.parameters.on_change(self._configure)
        values = self.parameters.values
        self.lane_publisher = self.create_publisher(PolygonStamped, "row/lane", command_qos())
        self.borders_publisher = self.create_publisher(PolygonStamped, "row/borders",
                                                       command_qos())
        self.obstacles_publisher = self.create_publisher(PointCloud2, "row/obstacles",
                                                         command_qos())
        self.status_publisher = self.create_publisher(String, "row/status", command_qos())
        self.arrival_publisher = self.create_publisher(TimeReference, "row/frame_arrival",
                                                       command_qos())
        # What the supervisor really sent: the rover's motion for the obstacle memory.
        self.create_subscription(TwistStamped, "supervisor/command", self._on_applied,
                                 command_qos())
        # The mission's phase: a row's width is remembered only in that row.
        self.in_row = True
        self.create_subscription(String, "supervisor/progress", self._on_progress,
                                 latched_qos())
        self.markers_publisher = self.create_publisher(MarkerArray, "row/markers", 1)
        self.diagnostics_publisher = self.create_publisher(DiagnosticArray, "diagnostics", 10)
        self.total_times = RollingTimes()
        self.transport_times = RollingTimes()  # publication to arrival [ms]
        self.frames = 0
        self.rejected = 0
        self.statuses: dict[str, int] = {}
        self.last_result: RowFitResult | None = None
        self.last_status: RowStatus | None = None
        self.last_stamp: float | None = None
        self.odometer = odometer(values)
        subscribe_odometry(self, values["odom_topic"], self.odometer)
        self.last_command_time = float("-inf")
        self.memory_stamp: float | None = None
        self.extrinsics = SensorExtrinsics(self, values)
        self._configure(values)
        self.sensor = SensorInput(self, values, self._on_frame, self._reject,
                                  colour=values["traversable_vegetation"])
        source = self.sensor.topic
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f"row detector on {source} ({values['qos_reliability']}, depth "
            f"{values['qos_depth']}), lane {values['lane_mode']}, "
            f"margin {values['safety_margin']} m")

    def _configure(self, values: dict[str, Any]) -> None:
        self.extrinsics.configure(values)
        # tf2's pose outlives a parameter change (a lane change, say); the mount's does not.
        body = getattr(self, "body", None)
        if body is None or not self.extrinsics.use_tf:
            body = camera_mount(values).matrix(optical=False)
        self._build(values, body)

    def _build(self, values: dict[str, Any], body: np.ndarray) -> None:
        """The fitter and the obstacle memory for a sensor whose body sits at `body`."""
        self.body = body
        self.fitter = row_fitter(values, body)
        self.fitter.set_in_row(self.in_row)  # a rebuilt fitter keeps the phase
        optical = body.copy()
        optical[:3, :3] = body[:3, :3] @ OPTICAL_TO_BODY
        self.memory = ObstacleMemory(optical, memory_config(values))
        self.evidence = ObstacleEvidence(evidence_config(values))
        self.memory_stamp = None

    def _sensor_to_base(self, frame_id: str) -> np.ndarray | None:
        """The frame's transform into base_frame (None: refused); the fitter's and the
        memory's sensor geometry follow it when it differs from theirs (the first frame with
        tf2's pose, or a moved mount)."""
        matrix = self.extrinsics.sensor_to_base(frame_id)
        if matrix is None or frame_id == self.parameters.values["base_frame"]:
            return matrix
        body = body_matrix(matrix, frame_id)
        if not np.allclose(body, self.body, atol=1e-3):
            self._build(self.parameters.values, body)
        return matrix

    def _on_applied(self, message: TwistStamped) -> None:
        applied = applied_command(self, message)
        if applied is not None:
            self.odometer.add_command(*applied)
            self.last_command_time = applied[0]

    def _on_progress(self, message: String) -> None:
        """supervisor/progress: in a row or in a headland turn (see RowFitter.set_in_row).
        A message not understood changes nothing."""
        in_row = progress_in_row(message.data)
        if in_row is None:
            self.get_logger().warning(f"supervisor/progress not understood: "
                                      f"{message.data[:80]!r}", throttle_duration_sec=5.0)
            return
        self.in_row = in_row
        self.fitter.set_in_row(in_row)

    # Inputs -------------------------------------------------------------------------------
    def _on_frame(self, frame: SensorFrame) -> None:
        if not self._accept(frame.header):
            return
        sensor_to_base = self._sensor_to_base(frame.header.frame_id)
        if sensor_to_base is None:
            self._reject(frame.header, f"no pose for frame '{frame.header.frame_id}' in "
                                       f"'{self.parameters.values['base_frame']}'")
            return
        self._note_arrival(frame.header, frame.info)
        if self.fitter.config.traversable_vegetation and frame.colours is None:
            self.get_logger().warning(
                "traversable_vegetation needs a coloured cloud (rgb field); this input has "
                "none, so every obstacle point is kept", throttle_duration_sec=10.0)
        self._process(frame.points, frame.header, sensor_to_base, frame.colours, frame.pixels)

    def _accept(self, header) -> bool:
        expected = self.parameters.values["camera_frame"]
        base_frame = self.parameters.values["base_frame"]
        if expected and header.frame_id not in (expected, base_frame):
            self._reject(header, f"frame '{header.frame_id}' is neither camera_frame "
                                 f"'{expected}' nor '{base_frame}'")
            return False
        stamp = stamp_seconds(header.stamp)
        if self.last_stamp is not None and 0.0 <= self.last_stamp - stamp < 1.0:
            # A stuck driver republishes its last buffer: same stamp (or slightly older).
            self._reject(header, "frame not newer than the previous one (frozen stream?)")
            return False
        self.last_stamp = stamp
        max_age = self.parameters.values["max_frame_age"]
        if max_age > 0.0:
            age = self.get_clock().now().nanoseconds * 1e-9 - stamp
            if abs(age) > max_age:
                self._reject(header, f"frame stamped {age:+.2f} s from now (limit {max_age} s)")
                return False
        return True

    def _note_arrival(self, header, info: dict) -> None:
        """Separates the sensor's share of the latency (capture to publication) from ours.

        The DDS source timestamp is when the driver handed the frame to DDS, on the
        publisher's system clock; the transport, deserialisation and queueing after it are
        ours to answer for. Without one (an rmw that does not fill it) the arrival stands in.
        """
        now = self.get_clock().now().nanoseconds
        published = int(info.get("source_timestamp") or 0) if isinstance(info, dict) else 0
        if not 0 < now - published < 10**10:  # missing, or another machine's clock
            published = now
        self.transport_times.add((now - published) * 1e-6)
        arrival = TimeReference(time_ref=header.stamp, source=header.frame_id)
        arrival.header.stamp = Time(nanoseconds=published).to_msg()
        arrival.header.frame_id = self.parameters.values["base_frame"]
        self.arrival_publisher.publish(arrival)

    def _reject(self, header, reason: str) -> None:
        self.rejected += 1
        self.get_logger().warning(f"no row: {reason}", throttle_duration_sec=2.0)
        self._publish(None, header, RowStatus.INVALID_INPUT)

    # Core ---------------------------------------------------------------------------------
    def _process(self, points: np.ndarray, header, sensor_to_base: np.ndarray,
                 colours: np.ndarray | None = None, pixels: int | None = None) -> None:
        start = time.perf_counter()
        try:
            result = self._fit(points, header, sensor_to_base, colours, pixels)
        except Exception as error:  # a bug must cost one frame, not the node and its memory
            self.get_logger().error(f"row fit failed ({type(error).__name__}: {error}); "
                                    "frame dropped", throttle_duration_sec=2.0)
            self._reject(header, "row fit failed")
            return
        optical = points if is_optical_frame(header.frame_id) else None
        result = self._remembered(result, stamp_seconds(header.stamp), optical)
        self.total_times.add((time.perf_counter() - start) * 1e3)
        self.frames += 1
        self.last_result = result
        self._publish(result, header, result.status)

    def _fit(self, points: np.ndarray, header, sensor_to_base: np.ndarray,
             colours: np.ndarray | None, pixels: int | None = None) -> RowFitResult:
        if header.frame_id == self.parameters.values["base_frame"]:
            return self.fitter.fit(points, colours, pixels)
        if is_optical_frame(header.frame_id):
            # The fast path crops on the optical depth axis before transforming.
            return self.fitter.fit_camera(points, sensor_to_base, colours, pixels)
        # A body-frame sensor (a lidar sees behind and below itself): transform first.
        return self.fitter.fit(transform_points(points, sensor_to_base), colours, pixels)

    def _remembered(self, result: RowFitResult, stamp: float,
                    frame_optical: np.ndarray | None = None) -> RowFitResult:
        """The frame's obstacle points with evidence (only those are remembered), plus those
        the camera lost sight of up close."""
        timeout = self.memory.config.command_timeout
        motion = None
        known = (stamp - self.last_command_time <= timeout
                 or self.odometer.odometry_fresh(stamp))
        if self.memory_stamp is not None and known:
            motion = self.odometer.motion(self.memory_stamp, stamp)
        self.memory_stamp = stamp
        return self.memory.remembered(self.evidence.confirmed(result, motion), motion,
                                      frame_optical, stamp)

    def _publish(self, result: RowFitResult | None, source_header, status: RowStatus) -> None:
        header = make_header(self.parameters.values["base_frame"], source_header.stamp)
        self.statuses[status.value] = self.statuses.get(status.value, 0) + 1
        if status is not self.last_status:
            self.get_logger().info(f"row status {self.last_status} -> {status.value}")
            self.last_status = status
        lane: Lane | None = result.lane if result is not None and status.has_lane else None
        borders = None
        if result is not None and result.left_border and result.right_border:
            borders = Lane(result.left_border, result.right_border)
        elif result is not None and status is RowStatus.NEAR_PERPENDICULAR:
            # One border across the view: its direction seeds a fallback that has none yet.
            borders = result.direction_borders(
                self.fitter.last_row_width or self.fitter.config.nominal_row_width)
        obstacles = (result.obstacle_points if result is not None and lane is not None
                     else np.zeros((0, 3), np.float32))
        self.status_publisher.publish(String(data=status.value))
        self.obstacles_publisher.publish(points_to_cloud(obstacles, header))
        # The corridor spans the stretch of row actually seen, so a controller can tell a
        # fit on 4 m of plants from one on the last plant of the row.
        extent = result.seen_extent if result is not None else None
        span = {} if extent is None or extent[1] - extent[0] < 0.1 else {
            "x_near": extent[0], "x_far": extent[1]}
        self.borders_publisher.publish(lane_to_polygon(borders, header, **span))
        self.lane_publisher.publish(lane_to_polygon(lane, header, **span))
        if self.markers_publisher.get_subscription_count():
            self.markers_publisher.publish(row_markers(header, borders, lane, obstacles))

    def _publish_diagnostics(self) -> None:
        median, p95 = self.total_times.summary()
        result = self.last_result
        level = "ok" if result is not None and result.status.has_lane else "warn"
        values: dict[str, object] = {
            "frames": self.frames, "rejected": self.rejected,
            "fit_median_ms": median, "fit_p95_ms": p95,
            **dict(zip(("transport_median_ms", "transport_p95_ms"),
                       self.transport_times.summary(), strict=True)),
            **{f"status_{name}": count for name, count in self.statuses.items()},
        }
        if result is not None:
            values.update({f"stage_{k}_ms": v * 1e3 for k, v in result.stage_times.items()})
            values.update({f"count_{k}": v for k, v in result.stage_counts.items()})
        message = result.status.value if result is not None else "waiting for camera frames"
        self.diagnostics_publisher.publish(diagnostic_array(
            self.get_clock().now().to_msg(), "vineyard_nav: row_detector", "camera", level,
            message, values))


def main(args: list[str] | None = None) -> None:
    run_node(RowDetector, args)


if __name__ == "__main__":
    main()
