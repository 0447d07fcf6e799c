"""What a field bag must hold for `vineyard-nav replay` to run on it, and the `ros2 bag record`
line that records exactly that on the rover.

Replay reads one camera stream (a depth image, raw or compressedDepth, with its CameraInfo,
or the cloud), takes the camera mount from /tf_static, and the recorded odometry and commands
let a run be compared with what the rover did. Nothing else is needed, and recording less
(no colour images, no second cloud) keeps a field bag at a few MB per second.
"""

from __future__ import annotations

from vineyard_nav.tools.bags.camera_messages import (
    ALIGNED_DEPTH_TOPIC,
    ALIGNED_INFO_TOPIC,
    CLOUD_TOPIC,
    COMPRESSED_DEPTH_TOPIC,
    DEPTH_TOPIC,
    INFO_TOPIC,
)

ODOMETRY_TOPIC = "/platform/odom/filtered"
ODOMETRY_FRAME = "odom"
COMMAND_TOPIC = "/cmd_vel"
TF_STATIC_TOPIC = "/tf_static"
# Per camera stream: the camera topics replay reads.
CAMERA_TOPICS: dict[str, tuple[str, ...]] = {
    "compressed_depth": (COMPRESSED_DEPTH_TOPIC, INFO_TOPIC),
    "depth": (DEPTH_TOPIC, INFO_TOPIC),
    "aligned_depth": (ALIGNED_DEPTH_TOPIC, ALIGNED_INFO_TOPIC),
    "cloud": (CLOUD_TOPIC,),
}


def field_topics(camera: str = "compressed_depth") -> tuple[str, ...]:
    """Exactly the topics a field replay needs, for one camera stream."""
    if camera not in CAMERA_TOPICS:
        raise ValueError(f"camera stream must be one of {', '.join(CAMERA_TOPICS)}, "
                         f"got '{camera}'")
    return (*CAMERA_TOPICS[camera], TF_STATIC_TOPIC, ODOMETRY_TOPIC, COMMAND_TOPIC)


def ros2_bag_record_command(camera: str = "compressed_depth", output: str = "vineyard_field",
                            storage: str = "mcap") -> str:
    """The `ros2 bag record` line for the rover (ROS 2 Jazzy)."""
    return f"ros2 bag record -s {storage} -o {output} " + " ".join(field_topics(camera))
