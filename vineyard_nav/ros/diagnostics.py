"""Rolling statistics published as diagnostic_msgs, so rqt_robot_monitor shows our health."""

from __future__ import annotations

from collections import deque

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
