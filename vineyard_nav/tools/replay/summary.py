"""What an offline run comes to: fit and NMPC outcomes, commands and per-frame times over the
whole run, and the few lines the command prints of it."""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np

from vineyard_nav.tools.bags.bag_io import BadFrame, CameraSource
from vineyard_nav.tools.replay.run import OfflineRun


def statistics(values: list[float]) -> dict[str, float]:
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
    frame_ms = statistics([r["frame_ms"] for r in records])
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
        "command_v": statistics([r["v"] for r in records]),
        "command_omega": statistics([r["omega"] for r in records]),
        "obstacle_points": statistics([r["obstacle_count"] for r in records]),
        "ms_per_frame_median": frame_ms.get("median"), "ms_per_frame_p95": frame_ms.get("p95"),
        "ms_read_median": statistics([r["read_ms"] for r in records]).get("median"),
        "ms_fit_median": statistics([r["fit_ms"] for r in records]).get("median"),
        "ms_nmpc_median": statistics([r["nmpc_ms"] for r in records]).get("median"),
        "frames_per_second": fps, "source_rate_hz": source_rate,
        "realtime_factor": fps / source_rate if source_rate else None,
        "wall_seconds": elapsed,
    }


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
