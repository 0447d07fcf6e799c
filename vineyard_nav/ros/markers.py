"""RViz markers for what the row detector saw: borders, lane and obstacle points."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from vineyard_nav.core.geometry import Lane

_X_NEAR, _X_FAR = 0.0, 5.0


def _lines_marker(header: Header, identifier: int, namespace: str, lane: Lane | None,
                  colour: ColorRGBA, width: float) -> Marker:
    marker = Marker(header=header, ns=namespace, id=identifier, type=Marker.LINE_LIST)
    marker.action = Marker.ADD if lane is not None else Marker.DELETE
    marker.scale.x = width
    marker.color = colour
    marker.pose.orientation.w = 1.0
    if lane is not None:
        for line in (lane.left, lane.right):
            for x in (_X_NEAR, _X_FAR):
                marker.points.append(Point(x=x, y=float(line.y_at(x)), z=0.0))
    return marker


def row_markers(header: Header, borders: Lane | None, lane: Lane | None,
                obstacles: np.ndarray) -> MarkerArray:
    markers = MarkerArray()
    markers.markers.append(_lines_marker(header, 0, "borders", borders,
                                         ColorRGBA(r=0.1, g=0.4, b=1.0, a=1.0), 0.04))
    markers.markers.append(_lines_marker(header, 1, "lane", lane,
                                         ColorRGBA(r=0.1, g=0.9, b=0.2, a=1.0), 0.03))
    points = Marker(header=header, ns="obstacles", id=2, type=Marker.POINTS)
    points.scale.x = points.scale.y = 0.05
    points.color = ColorRGBA(r=1.0, g=0.2, b=0.1, a=1.0)
    points.pose.orientation.w = 1.0
    points.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in obstacles[:500]]
    markers.markers.append(points)
    return markers
