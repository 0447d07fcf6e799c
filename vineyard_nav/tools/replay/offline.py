"""`vineyard-nav replay BAG --offline`: every frame through the row fitter and the NMPC in this
process, as fast as they go, with the summary, per-frame records and plots of the run."""

from __future__ import annotations

import sys
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from vineyard_nav.core.row_fitting import RowFitResult
from vineyard_nav.core.transforms import is_optical_frame, transform_points
from vineyard_nav.tools.bags.bag_io import (
    BadFrame,
    Frame,
    FrameReader,
    InputError,
    find_camera_source,
    open_bag,
    resolve_bag,
    static_transforms,
)
from vineyard_nav.tools.bags.truth import compare_to_truth, read_ground_truth
from vineyard_nav.tools.replay import PROGRAM
from vineyard_nav.tools.replay.extrinsics import Extrinsics, mount_parameters
from vineyard_nav.tools.replay.frame_processor import FrameProcessor
from vineyard_nav.tools.replay.outputs import write_outputs
from vineyard_nav.tools.replay.prefetch import Prefetcher
from vineyard_nav.tools.replay.run import OfflineRun, Snapshot
from vineyard_nav.tools.replay.settings import Settings
from vineyard_nav.tools.replay.summary import summarise


def run_offline(bag: Path, topic: str | None = None, params: Path | None = None,
                output: Path | None = None, plots: bool = True, progress: bool = True,
                overlap: bool = True) -> OfflineRun:
    """Every frame through the fitter and the NMPC; outputs written when output is given.

    With overlap, reading and the row fit run in a second thread a frame or two ahead of the
    NMPC, so the two use both cores (the same results, in the same order, as the sequential
    loop without it). Reading and fitting share one thread: a third would add CPU and no
    speed, the threads then waiting on the GIL. `vineyard-nav bench replay` measures the
    frames per second.
    """
    from tqdm import tqdm

    settings = Settings.load(params)
    with open_bag(bag) as reader, ExitStack() as stages:
        source = find_camera_source(reader, topic)
        extrinsics = Extrinsics(static_transforms(reader), settings)
        processor = FrameProcessor(settings, extrinsics)
        total = reader.topics[source.topic].msgcount
        keep_from = total // 2
        frames = FrameReader(reader, source, settings.detector["depth_stride"])
        records: list[dict[str, Any]] = []
        bad: list[BadFrame] = []
        snapshot, last = None, None
        started = time.perf_counter()
        fits = processor.fitted(frames)
        if overlap:  # the thread stops (and is joined) before the bag closes
            fits = stages.enter_context(Prefetcher(fits, name="replay-read-fit"))
        for item in tqdm(fits, total=total, unit="frame", disable=None if progress else True,
                         desc="replay", file=sys.stderr):
            if isinstance(item, BadFrame):
                if not bad:
                    print(f"{PROGRAM}: frame {item.index} skipped: {item.reason} (further bad "
                          f"frames are only counted)", file=sys.stderr)
                bad.append(item)
                continue
            record, result, step, matrix = processor.control(item)
            records.append(record)
            last = (item.frame, result, step, matrix)
            if snapshot is None and item.frame.index >= keep_from and result.status.has_lane:
                snapshot = _snapshot(*last)
        elapsed = time.perf_counter() - started
        stages.close()
        if snapshot is None and last is not None:
            snapshot = _snapshot(*last)
    if frames.read_error:
        print(f"{PROGRAM}: stopped reading at a damaged part of the bag: {frames.read_error}",
              file=sys.stderr)
    if not records:
        reason = bad[0].reason if bad else "no frames"
        raise InputError(f"no usable frame on {source.topic} ({len(bad)} bad: {reason})")
    matrix, origin = extrinsics.matrix(source.frame_id)
    summary = summarise(records, bad, elapsed, source, origin, frames.read_error)
    summary["camera_parameters"] = mount_parameters(matrix, is_optical_frame(source.frame_id))
    truth = read_ground_truth(resolve_bag(bag))
    if truth is not None:
        summary["ground_truth"] = compare_to_truth(records, truth)
    run = OfflineRun(source, records, summary, snapshot)
    if output is not None:
        run.files = write_outputs(run, Path(output), plots, settings)
    return run


def _snapshot(frame: Frame, result: RowFitResult, step, matrix: np.ndarray) -> Snapshot:
    points = transform_points(frame.points, result.levelling_matrix @ matrix)
    return Snapshot(frame.index, frame.stamp, points, result, step.trajectory if step else None)
