"""Our nodes inside a Clearpath robot namespace: diagnostics on /<ns>/diagnostics, where the
robot's aggregator listens, and the supervisor's lane change reaching its own row detector."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter

from conftest import spin_until
from vineyard_nav.nodes.row_detector import RowDetector
from vineyard_nav.nodes.supervisor import SupervisorNode

NAMESPACE = "/j100_0000"


def test_lane_change_and_diagnostics_stay_inside_the_robot_namespace(executor, ros_context):
    supervisor = SupervisorNode(context=ros_context, namespace=NAMESPACE)
    detector = RowDetector(context=ros_context, namespace=NAMESPACE)
    observer = Node("observer", context=ros_context)
    for node in (supervisor, detector, observer):
        executor.add_node(node)
    reports: dict[str, list[DiagnosticArray]] = {"/j100_0000/diagnostics": [],
                                                  "/diagnostics": []}
    for topic, received in reports.items():
        observer.create_subscription(DiagnosticArray, topic, received.append, 10)

    assert spin_until(executor, supervisor.lane_client.service_is_ready)
    (result,) = supervisor.set_parameters([Parameter("lane_mode", value="left")])
    assert result.successful
    assert spin_until(executor, lambda: detector.parameters.values["lane_mode"] == "left")

    assert spin_until(executor, lambda: len(reports["/j100_0000/diagnostics"]) >= 2,
                      timeout=5.0)
    assert reports["/diagnostics"] == []
    names = {status.name for array in reports["/j100_0000/diagnostics"]
             for status in array.status}
    assert any("supervisor" in name for name in names), names
