"""The files an offline run leaves behind: per-frame records (frames.csv, frames.json), the
summary, the camera_* parameters of the replayed mount, and the plots."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import yaml

from vineyard_nav.tools.replay.run import OfflineRun
from vineyard_nav.tools.replay.settings import Settings


def write_outputs(run: OfflineRun, output: Path, plots: bool, settings: Settings) -> list[Path]:
    output.mkdir(parents=True, exist_ok=True)
    columns: list[str] = []
    for record in run.records:
        columns += [key for key in record if key not in columns]
    csv_path, json_path = output / "frames.csv", output / "frames.json"
    with csv_path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, restval="")
        writer.writeheader()
        for record in run.records:
            writer.writerow({k: "" if v is None else v for k, v in record.items()})
    json_path.write_text(json.dumps(run.records, indent=1, default=float))
    summary_path = output / "summary.json"
    summary_path.write_text(json.dumps(run.summary, indent=2, default=float))
    parameters_path = output / "camera_parameters.yaml"
    parameters_path.write_text(
        "# camera_* of the replayed stream (from " + run.summary["extrinsics"] + ")\n"
        + yaml.safe_dump({"/**": {"ros__parameters": run.summary["camera_parameters"]}}))
    files = [csv_path, json_path, summary_path, parameters_path]
    if plots:
        from vineyard_nav.tools.replay.plots import plot_timeline, plot_top_view

        title = f"{run.source.topic} ({run.source.layout})"
        files.append(plot_timeline(output / "timeline.png", run.records, title))
        if run.snapshot is not None:
            from vineyard_nav.nodes.row_detector import fitter_config

            files.append(plot_top_view(
                output / "top_view.png", run.snapshot, fitter_config(settings.detector),
                title))
    return files
