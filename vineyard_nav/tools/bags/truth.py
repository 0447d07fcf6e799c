"""The ground-truth sidecar of the bags vineyard_nav.tools.bags.record makes
(ground_truth.json beside metadata.yaml), and offline replay's fits scored against it."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


# Ground-truth sidecar (bags made by vineyard_nav.tools.bags.record) -------------------------
def read_ground_truth(directory: Path) -> dict[float, dict[str, Any]] | None:
    """Truth frames by stamp (microseconds), or None when the bag has no sidecar."""
    path = directory / "ground_truth.json"
    if not path.is_file():
        return None
    try:
        frames = json.loads(path.read_text())["frames"]
    except (ValueError, KeyError, TypeError):
        return None
    return {round(float(item["stamp"]), 6): item for item in frames}


def compare_to_truth(records: list[dict[str, Any]],
                     truth: dict[float, dict[str, Any]]) -> dict[str, Any]:
    """Per-frame border errors against the recorded truth, matched by stamp (OK fits)."""
    errors: dict[str, list[float]] = {key: [] for key in (
        "left_intercept", "right_intercept", "left_angle_deg", "right_angle_deg")}
    for record in records:
        true = truth.get(round(record["stamp"], 6))
        if true is None or record["status"] != "ok":
            continue
        for side in ("left", "right"):
            line = true[f"{side}_border"]
            intercept_error = abs(record[f"{side}_intercept"] - line["intercept"])
            angle_error = abs(math.degrees(math.atan(record[f"{side}_slope"])
                                           - math.atan(line["slope"])))
            record[f"{side}_intercept_error"] = intercept_error
            record[f"{side}_angle_error_deg"] = angle_error
            errors[f"{side}_intercept"].append(intercept_error)
            errors[f"{side}_angle_deg"].append(angle_error)
    compared = len(errors["left_intercept"])
    result: dict[str, Any] = {"frames_compared": compared}
    for key, values in errors.items():
        result[f"{key}_error_median"] = float(np.median(values)) if values else None
        result[f"{key}_error_max"] = float(np.max(values)) if values else None
    return result
