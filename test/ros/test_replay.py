"""`vineyard-nav replay`: offline accuracy on the sample bags, live delivery to the row detector
over DDS, and a clear exit 2 for every kind of unusable input."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PolygonStamped
from rclpy.parameter import Parameter

from conftest import REPOSITORY, as_a_background_job, spin_until
from vineyard_nav.cli import main as cli
from vineyard_nav.tools.bags.bag_io import TYPESTORE, BagWriter, InputError, open_bag
from vineyard_nav.tools.benchmarks.bench_replay import bench_replay, format_bench
from vineyard_nav.tools.replay.extrinsics import mount_parameters
from vineyard_nav.tools.replay.publish import _restamped
from vineyard_nav.tools.replay.settings import load_parameter_file

BAGS = REPOSITORY / "bags"
CLOUD_BAG, DEPTH_BAG, LIDAR_BAG = (BAGS / name for name in (
    "straight_cloud_mcap", "misaligned_depth_db3", "gappy_velodyne_mcap"))
COMPRESSED_BAG, ORDERED_BAG, ALIGNED_BAG = (BAGS / name for name in (
    "compressed_depth_mcap", "ordered_cloud_mcap", "aligned_depth_mcap"))
CLOUD_TOPIC = "/camera/camera/depth/color/points"
DEPTH_TOPIC = "/camera/camera/depth/image_rect_raw"
COMPRESSED_TOPIC = DEPTH_TOPIC + "/compressedDepth"
ALIGNED_TOPIC = "/camera/camera/aligned_depth_to_color/image_raw"


def replay(*arguments) -> int:
    return cli(["replay", *map(str, arguments)])


def copy_bag(source: Path, target: Path, change=None, skip_topics=()) -> Path:
    """Rewrite a bag message by message; change(topic, index, raw, reader) -> raw or None."""
    counters: dict[str, int] = {}
    with open_bag(source) as reader, BagWriter(target, "mcap") as writer:
        for connection, timestamp, raw in reader.messages():
            if connection.topic in skip_topics:
                continue
            index = counters.get(connection.topic, 0)
            counters[connection.topic] = index + 1
            data = bytes(raw) if change is None else change(connection.topic, index, raw, reader)
            writer.write(connection.topic, connection.msgtype, timestamp, data)
    return target


def median_errors(output: Path, bag: Path) -> dict[str, float]:
    """Per-frame border errors against the sidecar, computed here rather than by the tool."""
    records = json.loads((output / "frames.json").read_text())
    truth = {round(f["stamp"], 6): f for f in
             json.loads((bag / "ground_truth.json").read_text())["frames"]}
    errors: dict[str, list[float]] = {"intercept": [], "angle": []}
    for record in records:
        assert record["status"] in ("ok", "one_side_missing"), record["status"]
        true = truth[round(record["stamp"], 6)]
        for side in ("left", "right"):
            line = true[f"{side}_border"]
            errors["intercept"].append(abs(record[f"{side}_intercept"] - line["intercept"]))
            errors["angle"].append(abs(math.degrees(
                math.atan(record[f"{side}_slope"]) - math.atan(line["slope"]))))
    return {key: float(np.median(values)) for key, values in errors.items()}


# Offline --------------------------------------------------------------------------------------
@pytest.mark.parametrize("bag", [CLOUD_BAG, DEPTH_BAG, LIDAR_BAG, COMPRESSED_BAG, ORDERED_BAG,
                                 ALIGNED_BAG], ids=lambda b: b.name)
def test_offline_replay_matches_ground_truth_and_writes_everything(bag, tmp_path, capsys):
    assert replay(bag, "--offline", "--output", tmp_path) == 0
    errors = median_errors(tmp_path, bag)
    assert errors["intercept"] <= 0.10
    assert errors["angle"] <= 3.0
    for name in ("frames.csv", "frames.json", "summary.json", "camera_parameters.yaml",
                 "timeline.png", "top_view.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    summary = json.loads((tmp_path / "summary.json").read_text())
    frames = len(json.loads((bag / "ground_truth.json").read_text())["frames"])
    assert summary["frames"] == frames and summary["bad_frames"] == 0
    assert summary["extrinsics"] == "tf_static"
    assert summary["fit_success_rate"] == 1.0
    assert summary["frames_per_second"] > 0 and summary["ms_per_frame_p95"] > 0
    assert 0.0 <= summary["command_v"]["max"] <= 0.4 + 1e-9
    assert summary["command_omega"]["max"] <= 0.5 + 1e-9
    assert summary["ground_truth"]["frames_compared"] == frames
    header = (tmp_path / "frames.csv").read_text().splitlines()[0].split(",")
    for column in ("stamp", "status", "left_slope", "left_intercept", "right_slope",
                   "right_intercept", "lane_left_intercept", "obstacle_count", "v", "omega",
                   "nmpc_status", "stage_voxel_ms"):
        assert column in header
    assert "frames/s" in capsys.readouterr().out


def test_extrinsics_come_from_the_parameters_file_without_tf_static(tmp_path):
    bag = copy_bag(CLOUD_BAG, tmp_path / "no_tf", skip_topics={"/tf_static"})
    shutil.copy(CLOUD_BAG / "ground_truth.json", bag)
    output = tmp_path / "out"
    assert replay(bag, "--offline", "--params", "config/sim.yaml", "--output", output) == 0
    summary = json.loads((output / "summary.json").read_text())
    assert summary["extrinsics"] == "parameters config/sim.yaml"
    assert summary["camera_parameters"]["camera_x"] == pytest.approx(0.20)
    assert median_errors(output, bag)["intercept"] <= 0.10


def test_depth_in_32fc1_metres_replays_like_16uc1_millimetres(tmp_path):
    def to_metres(topic, index, raw, reader):
        if topic != "/camera/camera/depth/image_rect_raw":
            return bytes(raw)
        image = reader.deserialize(raw, "sensor_msgs/msg/Image")
        millimetres = image.data.view("<u2").reshape(image.height, image.width)
        metres = np.where(millimetres > 0, millimetres * np.float32(1e-3), np.nan)
        image.encoding, image.step = "32FC1", 4 * image.width
        image.data = np.ascontiguousarray(metres, dtype="<f4").view(np.uint8).reshape(-1)
        return bytes(reader.typestore.serialize_cdr(image, "sensor_msgs/msg/Image"))

    bag = copy_bag(DEPTH_BAG, tmp_path / "metres", to_metres)
    shutil.copy(DEPTH_BAG / "ground_truth.json", bag)
    output = tmp_path / "out"
    assert replay(bag, "--offline", "--output", output) == 0
    summary = json.loads((output / "summary.json").read_text())
    assert summary["layout"] == "32FC1" and summary["bad_frames"] == 0
    errors = median_errors(output, bag)
    assert errors["intercept"] <= 0.10 and errors["angle"] <= 3.0


def test_compressed_depth_in_32fc1_inverse_depth_replays_like_16uc1(tmp_path):
    """The raw 16UC1 bag re-encoded as image_transport encodes a 32FC1 metres image."""
    from vineyard_nav.core.compressed_depth import encode_compressed_depth

    bag = tmp_path / "inverse_depth"
    with open_bag(DEPTH_BAG) as reader, BagWriter(bag, "mcap") as writer:
        for connection, timestamp, raw in reader.messages():
            if connection.topic != DEPTH_TOPIC:
                writer.write(connection.topic, connection.msgtype, timestamp, bytes(raw))
                continue
            image = reader.deserialize(raw, "sensor_msgs/msg/Image")
            millimetres = image.data.view("<u2").reshape(image.height, image.width)
            metres = np.where(millimetres > 0, millimetres * np.float32(1e-3), np.nan)
            format_text, data = encode_compressed_depth(metres.astype(np.float32), "32FC1")
            types = TYPESTORE.types
            stamp = types["builtin_interfaces/msg/Time"](sec=image.header.stamp.sec,
                                                         nanosec=image.header.stamp.nanosec)
            compressed = types["sensor_msgs/msg/CompressedImage"](
                header=types["std_msgs/msg/Header"](stamp=stamp,
                                                    frame_id=image.header.frame_id),
                format=format_text, data=np.frombuffer(data, np.uint8))
            writer.write(COMPRESSED_TOPIC, "sensor_msgs/msg/CompressedImage", timestamp,
                         compressed)
    shutil.copy(DEPTH_BAG / "ground_truth.json", bag)
    output = tmp_path / "out"
    assert replay(bag, "--offline", "--output", output) == 0
    summary = json.loads((output / "summary.json").read_text())
    assert summary["kind"] == "compressed_depth" and summary["bad_frames"] == 0
    assert summary["layout"] == "32FC1; compressedDepth png"
    errors = median_errors(output, bag)
    assert errors["intercept"] <= 0.10 and errors["angle"] <= 3.0


def test_ordered_cloud_with_zero_points_for_no_depth_replays_like_nan(tmp_path):
    """realsense2_camera marks pixels without depth by (0, 0, 0) as well as by NaN."""
    def nan_to_zero(topic, index, raw, reader):
        if topic != CLOUD_TOPIC:
            return bytes(raw)
        cloud = reader.deserialize(raw, "sensor_msgs/msg/PointCloud2")
        records = cloud.data.view("<f4").reshape(-1, 5).copy()
        assert np.isnan(records[:, :3]).any()
        records[np.isnan(records[:, 0]), :3] = 0.0
        cloud.data = records.view(np.uint8).reshape(-1)
        return bytes(reader.typestore.serialize_cdr(cloud, "sensor_msgs/msg/PointCloud2"))

    bag = copy_bag(ORDERED_BAG, tmp_path / "zeros", nan_to_zero)
    shutil.copy(ORDERED_BAG / "ground_truth.json", bag)
    outputs = {}
    for name, source in (("nan", ORDERED_BAG), ("zero", bag)):
        outputs[name] = tmp_path / name
        assert replay(source, "--offline", "--output", outputs[name]) == 0
    nan, zero = (json.loads((outputs[name] / "frames.json").read_text()) for name in outputs)
    # Same points (the origin ones dropped), same fits.
    assert [r["points"] for r in zero] == [r["points"] for r in nan]
    for with_nan, with_zero in zip(nan, zero, strict=True):
        assert with_zero["left_intercept"] == pytest.approx(with_nan["left_intercept"])
        assert with_zero["right_slope"] == pytest.approx(with_nan["right_slope"])
    assert median_errors(outputs["zero"], bag)["intercept"] <= 0.10


def test_rvl_compressed_depth_replays_like_png_and_broken_rvl_frames_are_named(tmp_path):
    from vineyard_nav.core.compressed_depth import decode_compressed_depth, encode_compressed_depth

    def to_rvl(topic, index, raw, reader):
        if topic != COMPRESSED_TOPIC:
            return bytes(raw)
        image = reader.deserialize(raw, "sensor_msgs/msg/CompressedImage")
        millimetres = np.round(decode_compressed_depth(image)[0] * 1000).astype(np.uint16)
        image.format, data = encode_compressed_depth(millimetres, codec="rvl")
        image.data = np.frombuffer(data if index != 7 else data[:200], np.uint8)
        return bytes(reader.typestore.serialize_cdr(image, "sensor_msgs/msg/CompressedImage"))

    bag = copy_bag(COMPRESSED_BAG, tmp_path / "rvl", to_rvl)
    outputs = {}
    for name, source in (("png", COMPRESSED_BAG), ("rvl", bag)):
        outputs[name] = tmp_path / name
        assert replay(source, "--offline", "--output", outputs[name]) == 0
    summary = json.loads((outputs["rvl"] / "summary.json").read_text())
    assert summary["layout"] == "16UC1; compressedDepth rvl"
    assert (summary["frames"], summary["bad_frames"]) == (11, 1)
    assert "RVL" in " ".join(summary["bad_frame_reasons"])
    png, rvl = (json.loads((outputs[name] / "frames.json").read_text()) for name in outputs)
    del png[7]  # the frame cut short in the RVL copy
    assert [r["points"] for r in rvl] == [r["points"] for r in png]
    assert [r["left_intercept"] for r in rvl] == pytest.approx([r["left_intercept"] for r in png])


@pytest.mark.parametrize("camera", ["compressed_depth", "depth", "aligned_depth", "cloud"])
def test_a_bag_with_exactly_the_field_topics_replays(camera, tmp_path):
    """What `ros2 bag record` with the documented topics gives, for each camera stream."""
    from vineyard_nav.tools.bags.field_recording import field_topics
    from vineyard_nav.tools.bags.record import RecordOptions, record

    recorded = tmp_path / "recorded"
    record(RecordOptions(frames=5, output=recorded, streams=(camera,), rate=10.0,
                         resolution=(212, 120) if camera == "cloud" else None))
    with open_bag(recorded) as reader:
        extra = set(reader.topics) - set(field_topics(camera))
    bag = copy_bag(recorded, tmp_path / "field", skip_topics=extra)
    with open_bag(bag) as reader:
        assert set(reader.topics) == set(field_topics(camera))
    shutil.copy(recorded / "ground_truth.json", bag)  # to score it; replay needs none
    output = tmp_path / "out"
    assert replay(bag, "--offline", "--output", output) == 0
    summary = json.loads((output / "summary.json").read_text())
    assert summary["kind"] == ("depth" if camera == "aligned_depth" else camera)
    assert summary["extrinsics"] == "tf_static" and summary["bad_frames"] == 0
    assert summary["frames"] == 5
    errors = median_errors(output, bag)
    assert errors["intercept"] <= 0.10 and errors["angle"] <= 3.0


def test_bad_frames_inside_a_good_bag_are_skipped_counted_and_logged_once(tmp_path, capsys):
    def damage(topic, index, raw, reader):
        if topic != CLOUD_TOPIC:
            return bytes(raw)
        if index == 3:  # a cloud whose data is shorter than its header says
            message = reader.deserialize(raw, "sensor_msgs/msg/PointCloud2")
            message.data = message.data[:-40]
            return bytes(reader.typestore.serialize_cdr(message, "sensor_msgs/msg/PointCloud2"))
        if index == 6:  # bytes that are no PointCloud2 at all
            return b"\x00\x01\x00\x00" + b"\xff" * 12
        return bytes(raw)

    bag = copy_bag(CLOUD_BAG, tmp_path / "damaged", damage)
    output = tmp_path / "out"
    assert replay(bag, "--offline", "--output", output) == 0
    summary = json.loads((output / "summary.json").read_text())
    assert (summary["frames"], summary["bad_frames"]) == (10, 2)
    assert "data length" in " ".join(summary["bad_frame_reasons"])
    assert capsys.readouterr().err.count("skipped") == 1


# Bad input ------------------------------------------------------------------------------------
def _empty_bag(path: Path) -> Path:
    with BagWriter(path, "mcap"):
        pass
    return path


def _commands_only_bag(path: Path) -> Path:
    from vineyard_nav.ros.messages import make_twist

    with BagWriter(path, "sqlite3") as writer:
        for index in range(3):
            writer.write("/cmd_vel", "geometry_msgs/msg/Twist", index * 10**8,
                         make_twist(0.1, 0.0))
    return path


def _corrupt_bag(path: Path) -> Path:
    shutil.copytree(CLOUD_BAG, path)
    (path / f"{CLOUD_BAG.name}.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(2000))
    return path


BAD_INPUTS = {
    "missing": (lambda tmp: tmp / "missing", (), "no such bag"),
    "not_a_bag": (lambda tmp: tmp, (), "not a ROS 2 bag"),
    "corrupt": (_corrupt_bag, (), "cannot read bag"),
    "empty": (_empty_bag, (), "empty"),
    "no_camera": (_commands_only_bag, (), "no usable camera topic"),
    "unknown_topic": (lambda tmp: CLOUD_BAG, ("--topic", "/no/such/topic"), "is not in the bag"),
    "wrong_type_topic": (lambda tmp: CLOUD_BAG, ("--topic", "/cmd_vel"),
                         "which replay cannot use"),
    "missing_params": (lambda tmp: CLOUD_BAG, ("--params", "no_such.yaml"), "no parameters file"),
}
# --info lists any readable bag, camera or not, and ignores --topic / --params; publish mode
# (--rate) checks the bag and topic before it joins the ROS graph.
INFO_CASES = ("missing", "not_a_bag", "corrupt", "empty")


@pytest.mark.parametrize(("case", "mode"), [(case, "--offline") for case in BAD_INPUTS]
                         + [(case, "--info") for case in INFO_CASES]
                         + [(case, "--rate=1") for case in ("missing", "unknown_topic")])
def test_unusable_input_gives_one_line_and_exit_2(case, mode, tmp_path, capsys):
    make, extra, message = BAD_INPUTS[case]
    bag = make(tmp_path / "bag") if make.__name__.startswith("_") else make(tmp_path)
    assert replay(bag, mode, *extra, "--output", tmp_path / "out") == 2
    error = capsys.readouterr().err.strip()
    assert message in error
    assert len(error.splitlines()) == 1 and error.startswith("vineyard-nav replay: ")


def test_bad_parameter_value_is_refused_with_its_reason(tmp_path, capsys):
    params = tmp_path / "params.yaml"
    params.write_text("/**:\n  ros__parameters:\n    safety_margin: -1.0\n")
    assert replay(CLOUD_BAG, "--offline", "--params", params, "--output", tmp_path) == 2
    assert "safety_margin must be >= 0.0" in capsys.readouterr().err


def test_parameter_file_merges_wildcard_then_node_sections(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(
        "/**:\n  ros__parameters:\n    camera_z: 0.5\n    camera_x: 0.1\n"
        "/**/row_detector:\n  ros__parameters:\n    camera_z: 0.7\n"
        "/**/supervisor:\n  ros__parameters:\n    camera_x: 9.0\n")
    assert load_parameter_file(params, "row_detector") == {"camera_z": 0.7, "camera_x": 0.1}
    params.write_text("- not a mapping\n")
    with pytest.raises(InputError):
        load_parameter_file(params, "row_detector")


def test_info_lists_topics_types_counts_duration_and_the_camera(capsys):
    assert replay(DEPTH_BAG, "--info") == 0
    out = capsys.readouterr().out
    assert "sqlite3" in out and "duration 0.367 s" in out
    assert "/camera/camera/depth/image_rect_raw  sensor_msgs/msg/Image" in out
    assert "camera: /camera/camera/depth/image_rect_raw + /camera/camera/depth/camera_info" in out
    assert "camera_z=0.45" in out


def test_mount_parameters_invert_the_optical_transform():
    from vineyard_nav.core.transforms import camera_to_base_matrix

    matrix = camera_to_base_matrix(0.3, -0.1, 0.6, 0.02, 0.1, -0.05, optical=True)
    assert mount_parameters(matrix, optical=True) == pytest.approx(
        {"camera_x": 0.3, "camera_y": -0.1, "camera_z": 0.6, "camera_roll": 0.02,
         "camera_pitch": 0.1, "camera_yaw": -0.05}, abs=1e-6)


def test_restamping_changes_only_the_header_stamp():
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2

    with open_bag(CLOUD_BAG) as reader:
        connections = reader.topics[CLOUD_TOPIC].connections
        _, _, raw = next(reader.messages(connections=connections))
        restamped = _restamped(reader, bytes(raw), "sensor_msgs/msg/PointCloud2",
                               1_800_000_000_250_000_000)
    before, after = (deserialize_message(data, PointCloud2) for data in (bytes(raw), restamped))
    assert (after.header.stamp.sec, after.header.stamp.nanosec) == (1_800_000_000, 250_000_000)
    assert after.header.frame_id == before.header.frame_id
    assert bytes(after.data) == bytes(before.data) and after.width == before.width


def test_bench_reports_frames_per_second_and_the_real_time_ratio():
    result = bench_replay(resolutions=((106, 60),), frames=3, bags=[LIDAR_BAG])
    assert [row["bag"] for row in result["rows"]] == ["106x60", LIDAR_BAG.name]
    for row in result["rows"]:
        assert row["fps"] > 0 and row["realtime"] == pytest.approx(row["fps"] / 30.0)
    table = format_bench(result)
    assert "106x60" in table and "x 30 Hz" in table


# Publish mode ---------------------------------------------------------------------------------
def _mount_overrides(bag: Path) -> list[Parameter]:
    mount = json.loads((bag / "ground_truth.json").read_text())["camera_mount"]
    return [Parameter(f"camera_{key}", value=float(value)) for key, value in mount.items()]


def _interrupt(player: subprocess.Popen, grace: float = 30.0) -> str:
    """Ctrl-C, as a user would; a player still running after the grace period is dumped
    (faulthandler on SIGABRT) and the test fails with its signal masks and its tracebacks."""
    player.send_signal(signal.SIGINT)
    try:
        return player.communicate(timeout=grace)[1]
    except subprocess.TimeoutExpired:
        status = Path(f"/proc/{player.pid}/status").read_text()
        masks = " ".join(line for line in status.splitlines() if line.startswith("Sig"))
        player.send_signal(signal.SIGABRT)
        try:
            stderr = player.communicate(timeout=10)[1]
        except subprocess.TimeoutExpired:
            player.kill()
            stderr = player.communicate()[1]
        pytest.fail(f"replay still running {grace:g} s after SIGINT ({masks}):\n{stderr}")


@pytest.mark.parametrize(("bag", "overrides", "flags", "background"), [
    (CLOUD_BAG, {"max_frame_age": 0.0}, (), False),
    (DEPTH_BAG, {"input": "depth"}, ("--restamp",), True),
    (COMPRESSED_BAG, {"input": "compressed_depth"}, ("--restamp",), False),
    (ORDERED_BAG, {"max_frame_age": 0.0}, (), False),
    (ALIGNED_BAG, {"input": "depth", "depth_topic": ALIGNED_TOPIC,
                   "camera_info_topic": ALIGNED_TOPIC.rsplit("/", 1)[0] + "/camera_info"},
     ("--restamp",), False),
], ids=["cloud_raw_bytes", "depth_restamped_background_job", "compressed_depth_restamped",
        "ordered_cloud_raw_bytes", "aligned_depth_restamped"])
def test_publish_mode_feeds_a_live_row_detector_and_stops_on_ctrl_c(
        bag, overrides, flags, background, executor, ros_context):
    from rclpy.node import Node

    from vineyard_nav.nodes.row_detector import RowDetector

    parameters = _mount_overrides(bag) + [Parameter(k, value=v) for k, v in overrides.items()]
    detector = RowDetector(context=ros_context, parameter_overrides=parameters)
    listener = Node("lane_listener", context=ros_context)
    lanes: list[PolygonStamped] = []
    listener.create_subscription(PolygonStamped, "row/lane", lanes.append, 10)
    executor.add_node(detector)
    executor.add_node(listener)
    command = [sys.executable, "-X", "faulthandler", "-m", "vineyard_nav.cli", "replay",
               str(bag), "--loop", "--wait", "20", *flags]
    player = subprocess.Popen(
        as_a_background_job(command) if background else command,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ.copy())
    try:
        delivered = spin_until(
            executor, lambda: sum(1 for lane in lanes if lane.polygon.points) >= 5, timeout=60)
    finally:
        stderr = _interrupt(player)
    assert delivered, stderr
    assert player.returncode == 0, stderr
    assert "stopped" in stderr
    assert detector.rejected <= 2  # at most a frame racing its CameraInfo
    assert detector.statuses.get("ok", 0) >= 5
