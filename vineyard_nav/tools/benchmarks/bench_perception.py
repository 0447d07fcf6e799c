"""Row-fitting bench: the fast pipeline against the paper's literal order, in the same run.

Both read the same optical-frame frames and include the camera transform. The literal order
(Open3D voxel_down_sample and remove_statistical_outlier of the whole cloud, then the crop)
shares every later step, so the line difference isolates what the reordering changes.

Standalone: `python -m vineyard_nav.tools.benchmarks.bench_perception [--json] [--repeats N]`
measures synthetic D455-like frames; `vineyard-nav bench perception` feeds simulator frames.
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # one BLAS/OpenMP thread, as the launch files set for the nodes
    os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import math

import numpy as np

from vineyard_nav.core.geometry import Line
from vineyard_nav.core.row_fitting import (
    RowFitResult,
    RowFitter,
    RowFitterConfig,
    baseline_fit_camera,
)
from vineyard_nav.core.transforms import CameraMount

# The mount synthetic_frame assumes: a D455 on a Jackal, 0.45 m up, looking level.
SYNTHETIC_MOUNT = CameraMount()
D455_FIELD_OF_VIEW = (math.radians(87.0), math.radians(58.0))
RESOLUTIONS = ((424, 240), (848, 480))


# Synthetic frames ----------------------------------------------------------------------------
def synthetic_frame(width: int = 848, height: int = 480, seed: int = 0) -> np.ndarray:
    """A D455-like optical-frame cloud (width * height, 3) float32 of a vineyard row.

    Every pixel ray is cast against flat ground, the leafy inner faces of the two rows (15 %
    holes, 6 cm leaf roughness, trunks below), and the next rows seen through the holes;
    rays beyond 15 m (sky, far field) and 2 % dropouts are NaN, and depth gets the D455's
    0.002 z^2 noise. The rover's heading and offset in the row vary with the seed.
    """
    rng = np.random.default_rng(seed)
    camera_to_base = SYNTHETIC_MOUNT.matrix(optical=True)
    optical = _pixel_rays(width, height)
    rays = optical @ camera_to_base[:3, :3].T
    origin = camera_to_base[:3, 3]
    yaw, offset = rng.uniform(-0.1, 0.1), rng.uniform(-0.2, 0.2)
    lateral_ray = -math.sin(yaw) * rays[:, 0] + math.cos(yaw) * rays[:, 1]
    along_ray = math.cos(yaw) * rays[:, 0] + math.sin(yaw) * rays[:, 1]
    lateral_origin = -math.sin(yaw) * origin[0] + math.cos(yaw) * origin[1] - offset
    along_origin = math.cos(yaw) * origin[0] + math.sin(yaw) * origin[1]
    count = len(rays)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(rays[:, 2] < 0.0, -origin[2] / rays[:, 2], np.inf)
        for face in (0.85, -0.85, 3.05, -3.05):
            outward = math.copysign(1.0, face) * rng.uniform(0.0, 0.06, count)
            t = (face + outward - lateral_origin) / lateral_ray
            z = origin[2] + t * rays[:, 2]
            along = along_origin + t * along_ray
            canopy = (z > 0.5) & (z < 1.9) & (rng.random(count) > 0.15)
            trunk = (z >= 0.0) & (z <= 0.5) & (np.mod(along, 1.1) < 0.08)
            depth = np.minimum(depth, np.where((t > 0.0) & (canopy | trunk), t, np.inf))
    depth[~(depth < 15.0)] = np.nan
    depth[rng.random(count) < 0.02] = np.nan
    depth += rng.normal(0.0, 1.0, count) * 0.002 * depth**2
    return (optical * depth[:, None]).astype(np.float32)


def _pixel_rays(width: int, height: int) -> np.ndarray:
    """Optical-frame ray of every pixel, scaled to unit depth (z forward, x right, y down)."""
    u = ((np.arange(width) + 0.5) / width * 2.0 - 1.0) * math.tan(0.5 * D455_FIELD_OF_VIEW[0])
    v = ((np.arange(height) + 0.5) / height * 2.0 - 1.0) * math.tan(0.5 * D455_FIELD_OF_VIEW[1])
    u, v = np.meshgrid(u, v)
    return np.column_stack([u.ravel(), v.ravel(), np.ones(u.size)])


# Measurement ---------------------------------------------------------------------------------
def run(frames_by_resolution: dict[str, list[np.ndarray]], camera_to_base: np.ndarray,
        config: RowFitterConfig | None = None, repeats: int = 3,
        baseline_repeats: int | None = None) -> dict:
    """Per-stage and total median / p95 [ms] of both pipelines, their ratio, line difference.

    Each repeat runs every frame through the fast path and then the baseline, interleaved so
    that load from other processes hits both alike. The baseline is 10-50x slower, so it runs
    min(repeats, 2) times per frame unless baseline_repeats says otherwise. The first call of
    each pipeline (imports, allocation) is a discarded warm-up.
    """
    config = config or RowFitterConfig()
    baseline_repeats = min(repeats, 2) if baseline_repeats is None else baseline_repeats
    camera_to_base = np.asarray(camera_to_base, dtype=np.float64)
    result: dict = {"repeats": repeats, "baseline_repeats": baseline_repeats,
                    "resolutions": {}}
    for name, frames in frames_by_resolution.items():
        result["resolutions"][name] = _run_resolution(frames, camera_to_base, config, repeats,
                                                      baseline_repeats)
    return result


def _run_resolution(frames: list[np.ndarray], camera_to_base: np.ndarray,
                    config: RowFitterConfig, repeats: int, baseline_repeats: int) -> dict:
    fitter = RowFitter(config)
    fitter.fit_camera(frames[0], camera_to_base)
    baseline_fit_camera(frames[0], camera_to_base, config)
    fast_times: list[dict[str, float]] = []
    baseline_times: list[dict[str, float]] = []
    last_fast: list[RowFitResult] = []
    last_baseline: list[RowFitResult] = []
    for repeat in range(max(repeats, baseline_repeats)):
        for index, frame in enumerate(frames):
            if repeat < repeats:
                fitted = fitter.fit_camera(frame, camera_to_base)
                fast_times.append(fitted.stage_times)
                _keep_last(last_fast, index, fitted)
            if repeat < baseline_repeats:
                literal = baseline_fit_camera(frame, camera_to_base, config)
                baseline_times.append(literal.stage_times)
                _keep_last(last_baseline, index, literal)
    fast, baseline = _summary(fast_times), _summary(baseline_times)
    summary = {
        "frames": len(frames),
        "points": int(np.mean([len(frame) for frame in frames])),
        "fast": fast,
        "baseline": baseline,
        "ratio_median": _ratio(baseline, fast, "median_ms"),
        "ratio_p95": _ratio(baseline, fast, "p95_ms"),
        "statuses": {"fast": _tally(last_fast), "baseline": _tally(last_baseline)},
    }
    if last_fast and last_baseline:
        summary["line_difference"] = _line_difference(last_fast, last_baseline)
        summary["status_agreement"] = sum(
            a.status is b.status for a, b in zip(last_fast, last_baseline, strict=True)
        ) / len(last_fast)
    return summary


def _keep_last(results: list[RowFitResult], index: int, result: RowFitResult) -> None:
    if index < len(results):
        results[index] = result
    else:
        results.append(result)


def _summary(samples: list[dict[str, float]]) -> dict:
    """{"stages": {stage: {median_ms, p95_ms}}, "total": {...}} over all samples."""
    if not samples:
        return {"stages": {}, "total": {}}
    stages: dict[str, list[float]] = {}
    for sample in samples:
        for stage, seconds in sample.items():
            stages.setdefault(stage, []).append(1e3 * seconds)
    table = {stage: {"median_ms": float(np.median(values)),
                     "p95_ms": float(np.percentile(values, 95))}
             for stage, values in stages.items()}
    total = table.pop("total", {"median_ms": math.nan, "p95_ms": math.nan})
    return {"stages": table, "total": total, "samples": len(samples)}


def _ratio(baseline: dict, fast: dict, key: str) -> float:
    slow, quick = baseline.get("total", {}).get(key), fast.get("total", {}).get(key)
    return float(slow / quick) if slow and quick else math.nan


def _tally(results: list[RowFitResult]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for result in results:
        counts[result.status.value] = counts.get(result.status.value, 0) + 1
    return counts


def _line_difference(fast: list[RowFitResult], baseline: list[RowFitResult]) -> dict:
    """Max and mean |slope| and |intercept| differences of the borders both paths found."""
    slopes, intercepts = [], []
    for a, b in zip(fast, baseline, strict=True):
        pairs: list[tuple[Line | None, Line | None]] = [(a.left_border, b.left_border),
                                                         (a.right_border, b.right_border)]
        for mine, theirs in pairs:
            if mine is not None and theirs is not None:
                slopes.append(abs(mine.slope - theirs.slope))
                intercepts.append(abs(mine.intercept - theirs.intercept))
    if not slopes:
        return {"compared": 0}
    return {"compared": len(slopes),
            "slope_max": float(np.max(slopes)), "slope_mean": float(np.mean(slopes)),
            "intercept_max_m": float(np.max(intercepts)),
            "intercept_mean_m": float(np.mean(intercepts))}


# Report --------------------------------------------------------------------------------------
def format_table(result: dict) -> str:
    """Plain-text table: one block per resolution, stages in pipeline order, then totals."""
    lines = []
    for name, block in result["resolutions"].items():
        fast, baseline = block["fast"], block["baseline"]
        lines.append(
            f"{name}: {block['frames']} frames, ~{block['points'] / 1e3:.0f}k points, "
            f"{fast.get('samples', 0)} fast / {baseline.get('samples', 0)} baseline runs")
        lines.append(f"  {'stage [ms]':<11}{'fast med':>10}{'fast p95':>10}"
                     f"{'literal med':>13}{'literal p95':>13}")
        stages = list(fast["stages"]) + [s for s in baseline["stages"] if s not in fast["stages"]]
        for stage in [*stages, "total"]:
            mine = fast["total"] if stage == "total" else fast["stages"].get(stage, {})
            theirs = baseline["total"] if stage == "total" else baseline["stages"].get(stage, {})
            lines.append(f"  {stage:<11}{_ms(mine, 'median_ms'):>10}{_ms(mine, 'p95_ms'):>10}"
                         f"{_ms(theirs, 'median_ms'):>13}{_ms(theirs, 'p95_ms'):>13}")
        lines.append(f"  literal / fast: {block['ratio_median']:.1f}x median, "
                     f"{block['ratio_p95']:.1f}x p95")
        difference = block.get("line_difference", {})
        if difference.get("compared"):
            lines.append(
                f"  line difference over {difference['compared']} borders: slope max "
                f"{difference['slope_max']:.4f} (mean {difference['slope_mean']:.4f}), "
                f"intercept max {difference['intercept_max_m']:.3f} m "
                f"(mean {difference['intercept_mean_m']:.3f} m)")
        if "status_agreement" in block:
            lines.append(f"  statuses fast {block['statuses']['fast']}, literal "
                         f"{block['statuses']['baseline']}, agreement "
                         f"{block['status_agreement']:.0%}")
    return "\n".join(lines)


def _ms(entry: dict, key: str) -> str:
    value = entry.get(key)
    return "-" if value is None or not math.isfinite(value) else f"{value:.2f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--repeats", type=int, default=3, help="runs of every frame")
    parser.add_argument("--frames", type=int, default=3, help="synthetic frames per size")
    arguments = parser.parse_args(argv)
    frames = {f"{width}x{height}": [synthetic_frame(width, height, seed)
                                    for seed in range(arguments.frames)]
              for width, height in RESOLUTIONS}
    result = run(frames, SYNTHETIC_MOUNT.matrix(), RowFitterConfig(), arguments.repeats)
    if arguments.json:
        print(json.dumps(result, indent=2, default=float))
    else:
        print(format_table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
