"""Offline replay speed: frames per second of the row fit and the NMPC on every frame of
RealSense-cloud bags recorded from the simulator, against the camera's 30 Hz."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from vineyard_nav.tools.replay.offline import run_offline
from vineyard_nav.tools.replay.summary import statistics

CAMERA_RATE = 30.0
BENCH_RESOLUTIONS = ((424, 240), (848, 480))


def bench_replay(quick: bool = False, bags: list[Path] | None = None,
                 resolutions: tuple[tuple[int, int], ...] = BENCH_RESOLUTIONS,
                 frames: int | None = None) -> dict[str, Any]:
    """Offline frames per second on RealSense-cloud bags recorded here (uncompressed, so the
    figure is the pipeline's, not zstd's), plus any given bags."""
    from vineyard_nav.tools.bags.record import RecordOptions, record

    frames = frames or (8 if quick else 30)
    rows = []
    with tempfile.TemporaryDirectory(prefix="replay_bench_") as directory:
        for width, height in resolutions:
            path = Path(directory) / f"cloud_{width}x{height}"
            record(RecordOptions(frames=frames, output=path, resolution=(width, height),
                                 compress=False))
            rows.append(_bench_row(f"{width}x{height}", path))
        for bag in bags or []:
            rows.append(_bench_row(Path(bag).name, Path(bag)))
    return {"camera_rate_hz": CAMERA_RATE, "target_realtime": 2.0, "rows": rows}


def _bench_row(name: str, path: Path) -> dict[str, Any]:
    run = run_offline(path, plots=False, progress=False)
    s = run.summary
    points = statistics([r["points"] for r in run.records]).get("median", 0.0)
    return {"bag": name, "frames": s["frames"], "points": int(points),
            "read_ms": s["ms_read_median"], "fit_ms": s["ms_fit_median"],
            "nmpc_ms": s["ms_nmpc_median"], "frame_ms_median": s["ms_per_frame_median"],
            "frame_ms_p95": s["ms_per_frame_p95"], "fps": s["frames_per_second"],
            "realtime": s["frames_per_second"] / CAMERA_RATE}


def format_bench(result: dict[str, Any]) -> str:
    header = (f"{'bag':<12} {'frames':>6} {'points':>7} {'read':>6} {'fit':>6} {'nmpc':>6} "
              f"{'median':>7} {'p95':>6} {'fps':>6} {'x 30 Hz':>8}")
    lines = [header, "-" * len(header)]
    for row in result["rows"]:
        lines.append(
            f"{row['bag']:<12} {row['frames']:>6} {row['points']:>7} {row['read_ms']:>6.1f} "
            f"{row['fit_ms']:>6.1f} {row['nmpc_ms']:>6.1f} {row['frame_ms_median']:>7.1f} "
            f"{row['frame_ms_p95']:>6.1f} {row['fps']:>6.1f} {row['realtime']:>7.2f}x")
    lines.append(f"times in ms per frame (medians); read + fit run in a thread beside the "
                 f"nmpc, so their sum (median) exceeds 1000 / fps; fps over the whole loop "
                 f"including bag reading; target >= {result['target_realtime']:g}x real time at "
                 f"848x480")
    return "\n".join(lines)
