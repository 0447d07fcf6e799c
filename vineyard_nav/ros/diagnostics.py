"""Rolling statistics published as diagnostic_msgs, so rqt_robot_monitor shows our health."""

from __future__ import annotations

from collections import OrderedDict, deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
          "error": DiagnosticStatus.ERROR, "stale": DiagnosticStatus.STALE}


class RollingTimes:
    """Median and p95 of the last few hundred durations (milliseconds)."""

    def __init__(self, size: int = 300) -> None:
        self._values: deque[float] = deque(maxlen=size)

    def add(self, milliseconds: float) -> None:
        self._values.append(milliseconds)

    def summary(self) -> tuple[float, float]:
        if not self._values:
            return float("nan"), float("nan")
        values = np.fromiter(self._values, dtype=float)
        return float(np.median(values)), float(np.percentile(values, 95))

    def __len__(self) -> int:
        return len(self._values)


class ForwardLatencies:
    """The two latencies of each forwarded command, up to its hand-off to DDS [ms]: from the
    camera frame's capture stamp, and from the frame's publication by its driver (the DDS
    source timestamp the row detector passes on in row/frame_arrival)."""

    def __init__(self, size: int = 300) -> None:
        self.capture = RollingTimes(size)
        self.pipeline = RollingTimes(size)
        self.publications: OrderedDict[int, float] = OrderedDict()  # frame stamp [ns] -> [s]

    def note_publication(self, stamp_nanoseconds: int, published: float) -> None:
        """When the driver published the frame with this capture stamp."""
        self.publications[stamp_nanoseconds] = published
        while len(self.publications) > 64:  # a few seconds of frames
            self.publications.popitem(last=False)

    def note_forwarded(self, now: float, stamp_nanoseconds: int, stamp: float) -> None:
        """A command computed from the frame with this capture stamp is sent `now`."""
        age = now - stamp
        if 0.0 <= age < 10.0:
            self.capture.add(age * 1e3)
        published = self.publications.get(stamp_nanoseconds)
        if published is not None and 0.0 <= now - published < 10.0:
            self.pipeline.add((now - published) * 1e3)


def diagnostic_array(stamp, name: str, hardware_id: str, level: str, message: str,
                     values: dict[str, object]) -> DiagnosticArray:
    status = DiagnosticStatus(level=LEVELS[level], name=name, message=message,
                              hardware_id=hardware_id)
    status.values = [KeyValue(key=key, value=_text(value)) for key, value in values.items()]
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = [status]
    return array


def _text(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)
