"""Our nodes' endpoints: no QoS-event handlers between our own nodes, warnings at the edges."""

from __future__ import annotations


def handler_counts(node) -> dict[str, int]:
    endpoints = [*node.subscriptions, *node.publishers]
    return {endpoint.topic_name: len(endpoint.event_handlers) for endpoint in endpoints}


def test_internal_endpoints_have_no_event_handlers_and_external_ones_keep_them(ros_context):
    from vineyard_nav.nodes.row_detector import RowDetector
    from vineyard_nav.nodes.supervisor import SupervisorNode

    detector = RowDetector(context=ros_context)
    supervisor = SupervisorNode(context=ros_context)
    try:
        detector_counts, supervisor_counts = handler_counts(detector), handler_counts(supervisor)
        # The camera's cloud, the robot's cmd_vel and the emergency stop face other software:
        # a QoS or type mismatch there is a user's misconfiguration, and rclpy warns of it.
        assert detector_counts["/camera/camera/depth/color/points"] > 0
        assert supervisor_counts["/cmd_vel"] > 0
        assert supervisor_counts["/emergency_stop"] > 0
        internal = {"/row/lane", "/row/borders", "/row/obstacles", "/row/status",
                    "/supervisor/command", "/nmpc/cmd_vel", "/fallback/aligned"}
        counts = {**detector_counts, **supervisor_counts}
        assert internal <= set(counts)
        assert all(counts[topic] == 0 for topic in internal)
    finally:
        detector.destroy_node()
        supervisor.destroy_node()
