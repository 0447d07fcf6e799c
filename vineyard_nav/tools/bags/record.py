"""Record the built-in simulator into a ROS 2 bag, with the ground truth the bag alone lacks.

    python -m vineyard_nav.tools.bags.record --scenario straight_1p5 --frames 30 \
        --output bags/straight_cloud [--storage mcap|sqlite3] [--cloud] [--ordered-cloud] \
        [--depth] [--compressed-depth] [--aligned-depth] [--lidar] [--resolution 424x240]

Drives Simulation directly (no ROS graph, so it is deterministic and as fast as the ray
caster) with a small lateral P-law on the true pose, which keeps the rover in its row without
involving the code under test. The bag holds what the rover would record: the camera stream
(realsense2_camera topics and layouts, camera_messages), a Velodyne cloud, /tf_static,
/cmd_vel, the odometry on /platform/odom/filtered and the true pose on /sim/ground_truth.
ground_truth.json inside the bag folder gives, per frame, the true inner row borders in the
rover frame, so offline replay can be scored.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry

from vineyard_nav.core.transforms import OPTICAL_TO_BODY, CameraMount
from vineyard_nav.paths import scenario_file
from vineyard_nav.ros.messages import make_header, make_twist, realsense_cloud
from vineyard_nav.sim.lidar import Lidar, LidarModel
from vineyard_nav.sim.scenario import Scenario
from vineyard_nav.sim.simulation import Simulation
from vineyard_nav.sim.world import VineyardWorld
from vineyard_nav.tools.bags.bag_io import TYPESTORE, BagWriter, InputError, qos
from vineyard_nav.tools.bags.camera_messages import (
    ALIGNED_DEPTH_TOPIC,
    ALIGNED_INFO_TOPIC,
    CLOUD_TOPIC,
    COLOUR_OPTICAL_FRAME,
    COMPRESSED_DEPTH_TOPIC,
    DEPTH_TOPIC,
    INFO_TOPIC,
    LIDAR_FRAME,
    LIDAR_TOPIC,
    OPTICAL_FRAME,
    compressed_depth_messages,
    depth_messages,
    ordered_cloud,
    stamped,
    velodyne_cloud,
)
from vineyard_nav.tools.bags.field_recording import ODOMETRY_FRAME, ODOMETRY_TOPIC

CAMERA_FRAME = "camera_link"
BASE_FRAME = "base_link"
WORLD_FRAME = "world"
# Fixed start of the recorded clock: the same command records the same messages.
START_NS = 1_750_000_000 * 10**9
# The plants' foliage blobs reach 0.35-0.5 canopy widths from the row line (plants.py), so
# the inner face of the hedge lies on average 0.425 canopy widths inside it.
INNER_FACE_FRACTION = 0.425
# Where the true border lines are fitted ahead of the rover: what the camera sees of a row.
TRUTH_X_RANGE = (1.0, 5.0)
STREAMS = ("cloud", "ordered_cloud", "depth", "compressed_depth", "aligned_depth", "lidar")
CAMERA_STREAMS = frozenset(STREAMS) - {"lidar"}
IMAGE_STREAMS = frozenset(("ordered_cloud", "depth", "compressed_depth", "aligned_depth"))


@dataclass(frozen=True)
class RecordOptions:
    scenario: str = "straight_1p5"
    frames: int = 30
    output: Path = Path("output/recording")
    storage: str = "mcap"
    streams: tuple[str, ...] = ("cloud",)
    resolution: tuple[int, int] | None = None
    rate: float = 30.0
    lidar_rate: float = 10.0
    compressed_encoding: str = "16UC1"
    speed: float = 0.4
    seed: int | None = None
    compress: bool = True
    overwrite: bool = False


@dataclass(frozen=True)
class Recording:
    path: Path
    frames: int
    bytes: int
    ground_truth: Path


# Ground truth ---------------------------------------------------------------------------------
def _line_in_rover(polyline, pose: tuple[float, float, float]) -> dict[str, float]:
    """Least-squares y = slope x + intercept of a world polyline seen from the rover."""
    x, y, yaw = pose
    dx, dy = polyline.points[:, 0] - x, polyline.points[:, 1] - y
    local_x = math.cos(yaw) * dx + math.sin(yaw) * dy
    local_y = -math.sin(yaw) * dx + math.cos(yaw) * dy
    ahead = (local_x >= TRUTH_X_RANGE[0]) & (local_x <= TRUTH_X_RANGE[1])
    if np.count_nonzero(ahead) < 2:
        return {"slope": math.nan, "intercept": math.nan}
    slope, intercept = np.polyfit(local_x[ahead], local_y[ahead], 1)
    return {"slope": float(slope), "intercept": float(intercept)}


def border_truth(world: VineyardWorld, pose: tuple[float, float, float]) -> dict[str, Any]:
    """True inner borders (and plant-row lines) of the row the rover drives in."""
    inset = INNER_FACE_FRACTION * world.scenario.plants.canopy_width
    left, right = world.row_lines[1], world.row_lines[-1]
    return {
        "left_border": _line_in_rover(left.offset(-inset), pose),
        "right_border": _line_in_rover(right.offset(inset), pose),
        "left_row_line": _line_in_rover(left, pose),
        "right_row_line": _line_in_rover(right, pose),
    }


def steering(world: VineyardWorld, pose: tuple[float, float, float], speed: float,
             omega_max: float = 0.5) -> tuple[float, float]:
    """A P-law on the true lateral and heading errors: enough to stay in the row."""
    x, y, yaw = pose
    lateral = float(world.lateral_offset(x, y))
    heading = float(world.heading_error(x, y, yaw))
    omega = -1.0 * lateral - 1.5 * heading
    return speed, max(-omega_max, min(omega_max, omega))


# Messages -------------------------------------------------------------------------------------
def quaternion_from_rotation(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, stable for every angle)."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        return ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s,
                0.25 * s)
    i = int(np.argmax(np.diag(m)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (m[j, i] + m[i, j]) / s
    q[k] = (m[k, i] + m[i, k]) / s
    q[3] = (m[k, j] - m[j, k]) / s
    return q[0], q[1], q[2], q[3]


def _transform(parent: str, child: str, matrix: np.ndarray, nanoseconds: int):
    types = TYPESTORE.types
    x, y, z, w = quaternion_from_rotation(matrix[:3, :3])
    sec, nanosec = divmod(nanoseconds, 10**9)
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=parent)
    transform = types["geometry_msgs/msg/Transform"](
        translation=types["geometry_msgs/msg/Vector3"](x=float(matrix[0, 3]),
                                                       y=float(matrix[1, 3]),
                                                       z=float(matrix[2, 3])),
        rotation=types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w))
    return types["geometry_msgs/msg/TransformStamped"](header=header, child_frame_id=child,
                                                       transform=transform)


def tf_static(camera: CameraMount | None, lidar_to_base: np.ndarray | None, nanoseconds: int,
              colour: bool = False):
    """base_link -> camera_link -> camera_depth_optical_frame (and, with colour,
    camera_color_optical_frame at the same pose: the simulator has one view), as
    realsense2_camera's URDF, and base_link -> velodyne."""
    transforms = []
    if camera is not None:
        optical = np.eye(4)
        optical[:3, :3] = OPTICAL_TO_BODY
        transforms.append(_transform(BASE_FRAME, CAMERA_FRAME, camera.matrix(optical=False),
                                     nanoseconds))
        transforms.append(_transform(CAMERA_FRAME, OPTICAL_FRAME, optical, nanoseconds))
        if colour:
            transforms.append(_transform(CAMERA_FRAME, COLOUR_OPTICAL_FRAME, optical,
                                         nanoseconds))
    if lidar_to_base is not None:
        transforms.append(_transform(BASE_FRAME, LIDAR_FRAME, lidar_to_base, nanoseconds))
    return TYPESTORE.types["tf2_msgs/msg/TFMessage"](transforms=transforms)


def odometry(state, nanoseconds: int, frame_id: str = WORLD_FRAME) -> Odometry:
    message = Odometry()
    message.header = stamped(make_header(frame_id), nanoseconds)
    message.child_frame_id = BASE_FRAME
    position = message.pose.pose.position
    position.x, position.y, position.z = float(state.x), float(state.y), float(state.z)
    rotation = CameraMount(0, 0, 0, state.roll, state.pitch, state.yaw).matrix(optical=False)
    x, y, z, w = quaternion_from_rotation(rotation[:3, :3])
    orientation = message.pose.pose.orientation
    orientation.x, orientation.y, orientation.z, orientation.w = x, y, z, w
    message.twist.twist = make_twist(state.v, state.omega)
    return message


# Recording ------------------------------------------------------------------------------------
def _scenario(options: RecordOptions) -> Scenario:
    scenario = Scenario.from_yaml(scenario_file(options.scenario))
    if options.seed is not None:
        scenario = replace(scenario, seed=options.seed)
    if options.resolution is not None:
        width, height = options.resolution
        scenario = replace(scenario, camera=replace(scenario.camera, width=width, height=height))
    return scenario


def _prepare_output(options: RecordOptions) -> None:
    if options.output.exists():
        if not options.overwrite:
            raise InputError(f"{options.output} exists already (use --overwrite to replace it)")
        if not (options.output / "metadata.yaml").is_file():
            raise InputError(f"{options.output} exists and is not a bag: not overwriting it")
        shutil.rmtree(options.output)
    options.output.parent.mkdir(parents=True, exist_ok=True)


def record(options: RecordOptions) -> Recording:
    """Drive the simulator for options.frames frames of the first stream and write the bag."""
    unknown = set(options.streams) - set(STREAMS)
    if unknown or not options.streams:
        raise InputError(f"streams must be among {', '.join(STREAMS)}, got {options.streams}")
    if options.frames < 1:
        raise InputError("--frames must be at least 1")
    if {"cloud", "ordered_cloud"} <= set(options.streams):
        raise InputError("--cloud and --ordered-cloud are one topic: record one of them")
    if options.compressed_encoding not in ("16UC1", "32FC1"):
        raise InputError(f"--compressed-encoding must be 16UC1 or 32FC1, got "
                         f"{options.compressed_encoding}")
    _prepare_output(options)
    scenario = _scenario(options)
    simulation = Simulation.from_scenario(scenario)
    world = simulation.world
    with_camera = bool(CAMERA_STREAMS & set(options.streams))
    lidar = None
    if "lidar" in options.streams:
        # A VLP-16 turns 0.2 degrees per firing cycle at 10 Hz, 0.4 at 20 Hz.
        lidar = Lidar(world, LidarModel(azimuth_step_deg=0.02 * options.lidar_rate,
                                        rotation_rate_hz=options.lidar_rate))
    period = 1.0 / (options.rate if with_camera else options.lidar_rate)
    truth_frames: list[dict[str, Any]] = []
    with BagWriter(options.output, options.storage, options.compress) as bag:
        bag.write("/tf_static", "tf2_msgs/msg/TFMessage", START_NS,
                  tf_static(simulation.camera.mount if with_camera else None,
                            lidar.lidar_to_base if lidar else None, START_NS,
                            colour="aligned_depth" in options.streams),
                  offered=qos(latched=True, depth=1))
        next_lidar = 0.0
        for index in range(options.frames):
            now = index * period
            stamp = START_NS + round(now * 1e9)
            state = simulation.rover.state
            pose = (state.x, state.y, state.yaw)
            if with_camera:
                _write_camera(bag, simulation, options, stamp)
            if lidar is not None and now >= next_lidar - 1e-9:
                scan = lidar.scan(simulation.rover.base_to_world(), simulation.rng)
                bag.write(LIDAR_TOPIC, "sensor_msgs/msg/PointCloud2", stamp,
                          velodyne_cloud(scan, stamp))
                next_lidar += 1.0 / options.lidar_rate
            bag.write("/sim/ground_truth", "nav_msgs/msg/Odometry", stamp,
                      odometry(state, stamp))
            # The rover's own odometry: the simulated wheels slip nothing, so the true motion.
            bag.write(ODOMETRY_TOPIC, "nav_msgs/msg/Odometry", stamp,
                      odometry(state, stamp, ODOMETRY_FRAME))
            linear, angular = steering(world, pose, options.speed)
            bag.write("/cmd_vel", "geometry_msgs/msg/Twist", stamp, make_twist(linear, angular))
            truth_frames.append({
                "index": index, "stamp": stamp * 1e-9, "x": state.x, "y": state.y,
                "yaw": state.yaw, "lateral_offset": float(world.lateral_offset(state.x, state.y)),
                "heading_error": float(world.heading_error(state.x, state.y, state.yaw)),
                **border_truth(world, pose)})
            simulation.step(linear, angular, period, now + period)
    truth_path = options.output / "ground_truth.json"
    truth_path.write_text(json.dumps(_sidecar(options, scenario, simulation, truth_frames),
                                     indent=1))
    size = sum(item.stat().st_size for item in options.output.iterdir())
    return Recording(options.output, options.frames, size, truth_path)


def _write_camera(bag: BagWriter, simulation: Simulation, options: RecordOptions,
                  stamp: int) -> None:
    streams = options.streams
    frame = simulation.capture(with_images=bool(IMAGE_STREAMS & set(streams)))
    if "cloud" in streams:
        header = stamped(make_header(OPTICAL_FRAME), stamp)
        bag.write(CLOUD_TOPIC, "sensor_msgs/msg/PointCloud2", stamp,
                  realsense_cloud(frame.points, frame.rgb, header))
    elif "ordered_cloud" in streams:  # one driver publishes one of the two layouts
        bag.write(CLOUD_TOPIC, "sensor_msgs/msg/PointCloud2", stamp, ordered_cloud(frame, stamp))
    if "depth" in streams or "compressed_depth" in streams:
        image, info = depth_messages(frame, stamp)
        bag.write(INFO_TOPIC, "sensor_msgs/msg/CameraInfo", stamp, info)
        if "depth" in streams:
            bag.write(DEPTH_TOPIC, "sensor_msgs/msg/Image", stamp, image)
        if "compressed_depth" in streams:
            compressed, _ = compressed_depth_messages(frame, stamp, options.compressed_encoding)
            bag.write(COMPRESSED_DEPTH_TOPIC, "sensor_msgs/msg/CompressedImage", stamp,
                      compressed)
    if "aligned_depth" in streams:
        image, info = depth_messages(frame, stamp, COLOUR_OPTICAL_FRAME)
        bag.write(ALIGNED_INFO_TOPIC, "sensor_msgs/msg/CameraInfo", stamp, info)
        bag.write(ALIGNED_DEPTH_TOPIC, "sensor_msgs/msg/Image", stamp, image)


def _sidecar(options: RecordOptions, scenario: Scenario, simulation: Simulation,
             frames: list[dict[str, Any]]) -> dict[str, Any]:
    mount = simulation.camera.mount
    return {
        "scenario": scenario.name, "seed": scenario.seed, "storage": options.storage,
        "streams": list(options.streams),
        "resolution": [scenario.camera.width, scenario.camera.height],
        "rate": options.rate, "lidar_rate": options.lidar_rate,
        "compressed_encoding": options.compressed_encoding,
        "camera_mount": {"x": mount.x, "y": mount.y, "z": mount.z, "roll": mount.roll,
                         "pitch": mount.pitch, "yaw": mount.yaw},
        "border_definition": (
            f"row line offset inward by {INNER_FACE_FRACTION} x canopy_width "
            f"({INNER_FACE_FRACTION * scenario.plants.canopy_width:.3f} m), least squares over "
            f"x in {list(TRUTH_X_RANGE)} m ahead, rover frame (x forward, y left)"),
        "frames": frames,
    }


# Command line ---------------------------------------------------------------------------------
def _resolution(text: str) -> tuple[int, int]:
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"resolution must be WIDTHxHEIGHT, got {text}") from error
    if not (16 <= width <= 4096 and 16 <= height <= 4096):
        raise argparse.ArgumentTypeError(f"resolution {text} is out of range")
    return width, height


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m vineyard_nav.tools.bags.record",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="straight_1p5", help="name or YAML path")
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--output", type=Path, required=True, help="bag directory to create")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--cloud", action="store_true", help="RealSense PointCloud2 (default)")
    parser.add_argument("--ordered-cloud", action="store_true",
                        help="RealSense organised PointCloud2 (ordered_pc), NaN without depth")
    parser.add_argument("--depth", action="store_true", help="16UC1 depth image + CameraInfo")
    parser.add_argument("--compressed-depth", action="store_true",
                        help="compressedDepth CompressedImage (image_transport) + CameraInfo")
    parser.add_argument("--compressed-encoding", choices=("16UC1", "32FC1"), default="16UC1",
                        help="what the compressedDepth stream encodes")
    parser.add_argument("--aligned-depth", action="store_true",
                        help="aligned_depth_to_color 16UC1 image + its CameraInfo")
    parser.add_argument("--lidar", action="store_true", help="Velodyne VLP-16 PointCloud2")
    parser.add_argument("--resolution", type=_resolution, default=None,
                        help="camera WIDTHxHEIGHT (default: the scenario's, 424x240)")
    parser.add_argument("--rate", type=float, default=30.0, help="camera frame rate [Hz]")
    parser.add_argument("--lidar-rate", type=float, default=10.0, choices=(5.0, 10.0, 20.0),
                        help="VLP-16 rotation rate [Hz]; 20 halves the columns")
    parser.add_argument("--speed", type=float, default=0.4, help="forward speed [m/s]")
    parser.add_argument("--seed", type=int, default=None, help="override the scenario seed")
    parser.add_argument("--no-compress", action="store_true", help="write without zstd")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    return parser


def options_from(arguments: argparse.Namespace) -> RecordOptions:
    streams = tuple(name for name in STREAMS if getattr(arguments, name)) or ("cloud",)
    return RecordOptions(
        scenario=arguments.scenario, frames=arguments.frames, output=arguments.output,
        storage=arguments.storage, streams=streams, resolution=arguments.resolution,
        rate=arguments.rate, lidar_rate=arguments.lidar_rate,
        compressed_encoding=arguments.compressed_encoding, speed=arguments.speed,
        seed=arguments.seed, compress=not arguments.no_compress, overwrite=arguments.overwrite)


def main(argv: list[str] | None = None) -> int:
    arguments = build_parser().parse_args(argv)
    try:
        result = record(options_from(arguments))
    except (InputError, FileNotFoundError, ValueError) as error:
        print(f"record: {error}", file=sys.stderr)
        return 2
    print(f"wrote {result.path} ({result.frames} frames, {result.bytes / 1e6:.2f} MB) and "
          f"{result.ground_truth.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
