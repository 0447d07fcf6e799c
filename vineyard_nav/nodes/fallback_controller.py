"""fallback_controller: the paper's P-controller that turns the rover back into the row.

Trusts the row direction only from frames the fitter reports ok (or one side missing), and
from a short fit only if the row could have turned that way since the last trusted one (the
lane tracker's lane_tracking_* limits, read as the supervisor reads them); between them the
heading error is dead-reckoned from supervisor/command, the command the wheels really got.
Publishes fallback/cmd_vel (TwistStamped) and fallback/aligned (Bool) on every row frame
and at 10 Hz, so the supervisor can hand over whenever it needs to.
"""

from __future__ import annotations

import math
import time
from typing import Any

from geometry_msgs.msg import PolygonStamped, TwistStamped
from std_msgs.msg import Bool, String

from vineyard_nav.core.fallback import FallbackConfig, FallbackController
from vineyard_nav.core.geometry import RowStatus
from vineyard_nav.parameters import (
    ROBOT,
    ROW_CONSISTENCY,
    ParameterSpec,
    build_config,
    consistency_limits,
    dataclass_specs,
)
from vineyard_nav.ros.messages import (
    make_header,
    make_twist_stamped,
    polygon_extent,
    polygon_to_lane,
)
from vineyard_nav.ros.node_tools import GraphNode, command_qos, run_node
from vineyard_nav.ros.parameters import ParameterSet

NODE = (
    ParameterSpec("direction_timeout", 30.0,
                  "Forget the trusted row direction after this long without a good fit [s].",
                  1.0, 600.0),
    ParameterSpec("min_row_evidence", 1.5,
                  "Trust a row direction only from lines fitted on this much row [m]: at a "
                  "row end the fit on the last plant swings and would fake a misalignment.",
                  0.0, 10.0),
)
SPECS = (*ROBOT, *dataclass_specs(FallbackConfig, skip={"angular_velocity_max"}), *ROW_CONSISTENCY,
         *NODE)
TRUSTED = (RowStatus.OK, RowStatus.ONE_SIDE_MISSING)
HEARTBEAT_PERIOD = 0.1  # [s] the slowest this node publishes, with or without frames


def fallback_config(values: dict[str, Any]) -> FallbackConfig:
    return build_config(FallbackConfig, values, overrides={
        "angular_velocity_max": float(values["max_angular_speed"])})


class FallbackControllerNode(GraphNode):
    def __init__(self, **node_options: Any) -> None:
        super().__init__("fallback_controller", **node_options)
        self.parameters = ParameterSet(self, SPECS, fallback_config)
        self.parameters.on_change(lambda values: self._configure(values))
        self.command_publisher = self.create_publisher(TwistStamped, "fallback/cmd_vel",
                                                       command_qos())
        self.aligned_publisher = self.create_publisher(Bool, "fallback/aligned", command_qos())
        self.create_subscription(String, "row/status", self._on_status, command_qos())
        self.create_subscription(PolygonStamped, "row/borders", self._on_borders,
                                 command_qos())
        self.create_subscription(TwistStamped, "supervisor/command", self._on_applied,
                                 command_qos())
        self.status: RowStatus | None = None
        self.last_trusted = float("-inf")
        self.last_applied: float | None = None
        self.applied_angular = 0.0
        self.applied_linear = 0.0
        self.last_published = float("-inf")
        self._configure(self.parameters.values)
        self.create_timer(HEARTBEAT_PERIOD, self._on_timer)

    def _configure(self, values: dict[str, Any]) -> None:
        self.controller = FallbackController(fallback_config(values), consistency_limits(values))

    def _on_status(self, message: String) -> None:
        try:
            self.status = RowStatus(message.data)
        except ValueError:
            self.status = RowStatus.INVALID_INPUT

    def _on_borders(self, message: PolygonStamped) -> None:
        if self.status not in TRUSTED:
            seeding = self.controller.heading_error is None
            if seeding and self.status is RowStatus.NEAR_PERPENDICULAR:
                self._seed(message)
            self._publish()
            return
        try:
            borders = polygon_to_lane(message)
        except ValueError as error:
            self.get_logger().warning(f"bad borders polygon: {error}", throttle_duration_sec=5.0)
            return
        extent = polygon_extent(message)
        evidence = extent[1] - extent[0] if extent is not None else float("inf")
        if borders is not None and evidence >= self.parameters.values["min_row_evidence"]:
            seen = evidence if math.isfinite(evidence) else None
            if self.controller.set_row_line(borders.middle, seen):
                self.last_trusted = time.monotonic()
            else:
                self.get_logger().info(
                    f"{self.status.value} fit on {evidence:.2f} m of row at "
                    f"{borders.middle.angle:+.2f} rad refused: the row cannot have turned "
                    f"that far from the dead-reckoned {self.controller.heading_error:+.2f} rad",
                    throttle_duration_sec=2.0)
        self._publish()

    def _seed(self, message: PolygonStamped) -> None:
        """A first direction from a near-perpendicular fit: without any trusted frame yet (a
        rover started across the row) the fallback would otherwise hold still for good."""
        try:
            borders = polygon_to_lane(message)
        except ValueError:
            return
        if borders is not None:
            self.controller.seed_row_line(borders.middle)
            self.last_trusted = time.monotonic()
            self.get_logger().info(f"no trusted row direction yet: turning toward the "
                                   f"near-perpendicular fit ({borders.middle.angle:+.2f} rad)")

    def _on_applied(self, message: TwistStamped) -> None:
        """Dead reckoning: the row turns by -omega dt in the rover frame as the rover turns."""
        now = time.monotonic()
        if self.last_applied is not None:
            self.controller.advance(self.applied_angular, min(now - self.last_applied, 0.5),
                                    self.applied_linear)
        angular, linear = message.twist.angular.z, message.twist.linear.x
        self.applied_angular = angular if math.isfinite(angular) else 0.0
        self.applied_linear = linear if math.isfinite(linear) else 0.0
        self.last_applied = now

    def _on_timer(self) -> None:
        """Covers the gaps between frames only: every frame's borders already publish, and
        a second command per frame is one more wake-up of the supervisor for nothing."""
        if time.monotonic() - self.last_published >= 0.9 * HEARTBEAT_PERIOD:
            self._publish()

    def _publish(self) -> None:
        self.last_published = time.monotonic()
        if time.monotonic() - self.last_trusted > self.parameters.values["direction_timeout"]:
            if self.controller.heading_error is not None:
                self.get_logger().warning("row direction too old to trust; fallback stops")
            self.controller.reset()
        output = self.controller.step(0.0)  # turning is integrated from supervisor/command
        header = make_header(self.parameters.values["base_frame"],
                             self.get_clock().now().to_msg())
        self.command_publisher.publish(make_twist_stamped(*output.command, header))
        self.aligned_publisher.publish(Bool(data=bool(output.aligned)))


def main(args: list[str] | None = None) -> None:
    run_node(FallbackControllerNode, args)


if __name__ == "__main__":
    main()
