"""What an offline replay produces: the bag's camera source, one record per frame, the
summary, and one frame kept whole for the top-view plot. The replay writes it; the outputs
and the printed summary read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vineyard_nav.core.row_fitting import RowFitResult
from vineyard_nav.tools.bags.bag_io import CameraSource


@dataclass
class Snapshot:
    """One frame kept whole for the top-view plot."""

    index: int
    stamp: float
    points: np.ndarray  # (N, 3) in the fitter's levelled rover frame
    result: RowFitResult
    trajectory: np.ndarray | None


@dataclass
class OfflineRun:
    source: CameraSource
    records: list[dict[str, Any]]
    summary: dict[str, Any]
    snapshot: Snapshot | None
    files: list[Path] = field(default_factory=list)
