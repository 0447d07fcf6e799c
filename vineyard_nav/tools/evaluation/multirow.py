"""Multi-row missions in the evaluation: the missions the block scenarios stand for, what
the rover did lane by lane against the world's lane ground truth, and a top view of it.

Success means the right lanes, in order, each entered and driven to its end, with no
collision and a stop within STOP_WITHIN past the last row's end. Each turn is measured for
its time, how deep into the headland it went past the row end, and how well the rover sat in
the new lane ENTRY_DEPTH into it (lateral offset and heading error to the lane's centre line).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.supervision.context import SupervisorContext
from vineyard_nav.supervision.supervisor_config import SupervisorConfig

ENTRY_DEPTH = 2.0  # [m] into a new lane where its entry is judged
STOP_WITHIN = 4.0  # [m] past the last row's end the mission must have stopped
TRAVERSED_SLACK = 0.3  # [m] short of a lane's end still counts as driven to its end

# The mission each block scenario stands for (SupervisorConfig settings).
MISSIONS: dict[str, dict[str, Any]] = {
    "turn_left_2m": {"rows_to_traverse": 2, "first_turn": "left"},
    "turn_right_husky": {"rows_to_traverse": 2, "first_turn": "right"},
    "serpentine_4": {"rows_to_traverse": 4, "first_turn": "left"},
    "headland_skip": {"rows_to_traverse": 2, "first_turn": "left", "row_skip": 1},
    "curved_block": {"rows_to_traverse": 2, "first_turn": "left"},
}


def mission_settings(scenario: Scenario) -> dict[str, Any]:
    return dict(MISSIONS.get(scenario.name, {}))


@dataclass
class MultiRowTrace:
    """Ground truth per physics step with the supervisor's row and phase."""

    time: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)
    yaw: list[float] = field(default_factory=list)
    row: list[int] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)

    def add(self, time: float, x: float, y: float, yaw: float,
            context: SupervisorContext) -> None:
        self.time.append(time)
        self.x.append(x)
        self.y.append(y)
        self.yaw.append(yaw)
        self.row.append(context.row_index)
        self.phase.append(context.headland_phase().value)

    def add_sample(self, time: float, x: float, y: float, yaw: float, row: int,
                   phase: str) -> None:
        for name, value in (("time", time), ("x", x), ("y", y), ("yaw", yaw), ("row", row),
                            ("phase", phase)):
            getattr(self, name).append(value)

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: np.asarray(getattr(self, name)) for name in
                ("time", "x", "y", "yaw", "row", "phase")}


@dataclass
class MissionRecord:
    """What the metrics need of a mission, read off supervisor/progress over DDS (the
    lock-step loop hands its SupervisorContext, which has the same fields)."""

    config: SupervisorConfig
    rows_done: int = 0
    mission_failed: str = ""
    turn_times: list[tuple[float, float]] = field(default_factory=list)
    turn_reports: list[Any] = field(default_factory=list)


def from_progress(samples: np.ndarray, progress: list[tuple[float, dict[str, Any]]],
                  config: SupervisorConfig) -> tuple[MultiRowTrace, MissionRecord]:
    """The simulator's ground-truth samples (time on progress's clock), each with the row
    and phase of the last supervisor/progress message before it, and the mission's turns:
    from each phase change out of in_row to the next one back."""
    record, trace = MissionRecord(config), MultiRowTrace()
    times = np.array([time for time, _ in progress], dtype=float)
    turn_began: float | None = None
    previous = "in_row"
    for time, message in progress:
        phase = str(message.get("phase", "in_row"))
        if previous == "in_row" and phase not in ("in_row", "failed"):
            turn_began = time
        elif phase == "in_row" and previous != "in_row" and turn_began is not None:
            record.turn_times.append((turn_began, time))
            turn_began = None
        previous = phase
        record.rows_done = int(message.get("rows_done", record.rows_done))
        record.mission_failed = str(message.get("mission_failed", "") or "")
    for sample in samples:
        index = int(np.searchsorted(times, sample["time"], side="right")) - 1
        message = progress[index][1] if index >= 0 else {}
        trace.add_sample(float(sample["time"]), float(sample["x"]), float(sample["y"]),
                         float(sample["yaw"]), int(message.get("row_index", 0)),
                         str(message.get("phase", "in_row")))
    return trace, record


def planned_lanes(config) -> list[int]:
    """Lane index of each row of the mission: serpentine, (row_skip + 1) lanes a turn."""
    sign = 1 if config.first_turn == "left" else -1
    return [k * (config.row_skip + 1) * sign for k in range(config.rows_to_traverse)]


def _into_lane(world, lane: int, direction: int, x: np.ndarray, y: np.ndarray
               ) -> tuple[np.ndarray, float]:
    """Metres into the lane from the end it is entered at, and the lane's length."""
    block_lane = world.lane(lane)
    along = np.asarray(world.lane_progress(x, y, lane), dtype=float)
    length = block_lane.end - block_lane.start
    into = along - block_lane.start if direction > 0 else block_lane.end - along
    return into, length


def _row_metrics(world, trace: dict[str, np.ndarray], k: int, lane: int) -> dict[str, Any]:
    direction = 1 if k % 2 == 0 else -1
    in_row = (trace["row"] == k) & (trace["phase"] == "in_row")
    x, y, yaw = trace["x"][in_row], trace["y"][in_row], trace["yaw"][in_row]
    result: dict[str, Any] = {"row": k, "lane": lane, "entered": False, "traversed": False}
    if not len(x):
        return result
    into, length = _into_lane(world, lane, direction, x, y)
    offsets = np.asarray(world.lateral_offset(x, y, lane=lane), dtype=float)
    centre = world.lane(lane).centre_line
    along = np.asarray(world.lane_progress(x, y, lane), dtype=float)
    reference = np.asarray(centre.heading_at(along)) + (0.0 if direction > 0 else math.pi)
    heading = np.angle(np.exp(1j * (yaw - reference)))
    inside = (into >= 0.0) & (into <= length)
    result["traversed"] = bool(into.max() >= length - TRAVERSED_SLACK)
    result["mae"] = float(np.mean(np.abs(offsets[inside]))) if inside.any() else math.nan
    result["heading_std"] = float(np.std(heading[inside])) if inside.any() else math.nan
    deep = np.flatnonzero(into >= ENTRY_DEPTH)
    if len(deep):
        first = deep[0]
        result["entered"] = world.lane_at(float(x[first]), float(y[first])) == lane
        result["entry_offset"] = float(offsets[first])
        result["entry_heading_deg"] = float(math.degrees(heading[first]))
    result["past_end"] = float(into[-1] - length)
    return result


def _turn_depths(world, trace: dict[str, np.ndarray], lanes: list[int]) -> list[float]:
    """How far past each row end (along the lane left) the rover's centre went in its turn."""
    depths = []
    for k, lane in enumerate(lanes[:-1]):
        turning = (trace["row"] == k) & (trace["phase"] != "in_row")
        if not turning.any():
            continue
        into, length = _into_lane(world, lane, 1 if k % 2 == 0 else -1,
                                  trace["x"][turning], trace["y"][turning])
        depths.append(float(into.max() - length))
    return depths


def multirow_metrics(world, trace: MultiRowTrace, context: SupervisorContext | MissionRecord,
                     outcome: str) -> dict[str, Any]:
    arrays = trace.arrays()
    lanes = planned_lanes(context.config)
    rows = [_row_metrics(world, arrays, k, lane) for k, lane in enumerate(lanes)]
    turns = [end - begin for begin, end in context.turn_times]
    last = rows[-1]
    stopped = math.isfinite(last.get("past_end", math.nan)) and (
        last.get("past_end", math.inf) <= STOP_WITHIN)
    entries = rows[1:]
    success = (outcome == "goal_reached" and all(row["traversed"] for row in rows)
               and all(row["entered"] for row in entries) and stopped)
    maes = [row["mae"] for row in rows if math.isfinite(row.get("mae", math.nan))]
    return {
        "success": bool(success), "collision": outcome == "collision",
        "rows_done": context.rows_done, "mission_failed": context.mission_failed,
        "lanes": lanes, "rows": rows, "turn_times": turns,
        "turn_depths": _turn_depths(world, arrays, lanes),
        "cross_distances": [report.cross_distance for report in context.turn_reports],
        "entry_offsets": [row.get("entry_offset", math.nan) for row in entries],
        "entry_headings_deg": [row.get("entry_heading_deg", math.nan) for row in entries],
        "stopped_past_end": last.get("past_end", math.nan),
        "mae": float(np.mean(maes)) if maes else math.nan,
    }


def describe_multirow(name: str, metrics: dict[str, Any]) -> str:
    def listed(values, unit: str = "", digits: int = 2) -> str:
        return "[" + ", ".join(f"{value:.{digits}f}{unit}" for value in values) + "]"

    return (f"{name}: success {metrics['success']}, collision {metrics['collision']}, lanes "
            f"{metrics['lanes']}, rows done {metrics['rows_done']}, turn times "
            f"{listed(metrics['turn_times'], ' s', 1)}, depth past end "
            f"{listed(metrics['turn_depths'], ' m')}, entry offset at {ENTRY_DEPTH:g} m "
            f"{listed(metrics['entry_offsets'], ' m', 3)}, entry heading error "
            f"{listed(metrics['entry_headings_deg'], ' deg', 1)}, stopped "
            f"{metrics['stopped_past_end']:.2f} m past the last end, row MAE "
            f"{listed([row.get('mae', math.nan) for row in metrics['rows']], ' m', 3)}"
            + (f", failed: {metrics['mission_failed']}" if metrics["mission_failed"] else ""))


def format_multirow_table(rows: dict[str, list[dict[str, Any]]]) -> str:
    """Markdown: one line per multi-row run, worst turn of each measure."""
    lines = ["| scenario | success | collision | rows done | turn time max [s] | depth past "
             f"end max [m] | entry offset at {ENTRY_DEPTH:g} m, max abs [m] | entry heading "
             "error, max abs [deg] | stop past end [m] | row MAE mean [m] |",
             "|---|---|---|---|---|---|---|---|---|---|"]

    def worst(values) -> str:
        finite = [abs(value) for value in values if math.isfinite(value)]
        return f"{max(finite):.3f}" if finite and len(finite) == len(values) else "-"

    for name, runs in rows.items():
        for run in runs:
            if "turn_times" not in run:
                continue
            lines.append(
                f"| {name} | {run['success']} | {run['collision']} | {run['rows_done']}/"
                f"{len(run['lanes'])} | {worst(run['turn_times'])} | "
                f"{worst(run['turn_depths'])} | {worst(run['entry_offsets'])} | "
                f"{worst(run['entry_headings_deg'])} | {run['stopped_past_end']:.2f} | "
                f"{run['mae']:.3f} |")
    return "\n".join(lines)


PHASE_COLOURS = {"in_row": "#1f5fbf", "exiting": "#9467bd", "turning": "#d62728",
                 "crossing": "#ff7f0e", "entering": "#2ca02c", "failed": "black"}


def plot_multirow(directory: Path, world, trace: MultiRowTrace,
                  context: SupervisorContext | MissionRecord, title: str) -> Path:
    """Top view of the whole run: every row, the headland boundaries, the path by phase."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    arrays = trace.arrays()
    figure, axes = plt.subplots(figsize=(12, 7))
    plants = np.array([(plant.x, plant.y) for plant in world.plants])
    if len(plants):
        axes.scatter(plants[:, 0], plants[:, 1], s=4, c="#3f7f2f")
    for boundary in world.boundaries or ():
        axes.plot([boundary.start[0], boundary.end[0]], [boundary.start[1], boundary.end[1]],
                  color="#6b4f2f", lw=4, alpha=0.7)
    for lane in planned_lanes(context.config):
        line = world.lane_centre_line(lane)
        points = line.point_at(np.linspace(line.start, line.end, 200))
        axes.plot(points[:, 0], points[:, 1], "--", color="#777777", lw=0.8)
    phases = arrays["phase"]
    for phase, colour in PHASE_COLOURS.items():
        chosen = phases == phase
        if chosen.any():
            axes.scatter(arrays["x"][chosen], arrays["y"][chosen], s=2, c=colour, label=phase)
    shown = [np.column_stack((arrays["x"], arrays["y"])), plants.reshape(-1, 2)]
    shown += [np.array([boundary.start, boundary.end])[:, :2]
              for boundary in world.boundaries or ()]
    extent = np.concatenate(shown)
    axes.set_xlim(extent[:, 0].min() - 1.0, extent[:, 0].max() + 1.0)
    axes.set_ylim(extent[:, 1].min() - 1.5, extent[:, 1].max() + 1.5)
    axes.set_aspect("equal")
    axes.set_xlabel("x [m]")
    axes.set_ylabel("y [m]")
    axes.set_title(title)
    axes.legend(loc="upper right", markerscale=6)
    path = directory / f"{title.split(':')[0].replace(' ', '_')}_multirow.png"
    figure.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(figure)
    return path
