"""The parameter groups several nodes declare: the robot's limits, its motion source, its camera.

Each group is a tuple of ParameterSpecs written once; the helpers below turn a node's
parameter values into the core objects they describe. The schema's machinery (setting(),
ParameterSpec, validation, dataclass_specs) lives in vineyard_nav.core.settings and is
handed on from here, so a node imports its parameters from one place.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from vineyard_nav.core.lane_tracking import LaneTrackerConfig, tracker_consistency
from vineyard_nav.core.nmpc_config import NmpcConfig, VelocityLimits
from vineyard_nav.core.odometry import Odometer, OdometryConfig
from vineyard_nav.core.row_consistency import ConsistencyLimits
from vineyard_nav.core.settings import (
    ParameterSpec,
    ParameterValue,
    build_config,
    check_all,
    check_settings,
    dataclass_specs,
    defaults,
    field_spec,
    setting,
    spec_names,
    undescribed_fields,
)
from vineyard_nav.core.transforms import CameraMount

__all__ = [
    "CAMERA", "FOOTPRINT", "MOTION", "ROBOT", "ROW_CONSISTENCY", "ROW_END_HOLD", "TRACKER_PREFIX",
    "ParameterSpec", "ParameterValue", "build_config", "camera_mount", "check_all",
    "check_settings", "consistency_limits", "dataclass_specs", "defaults", "field_spec",
    "footprint_specs", "odometer", "planner_config", "setting", "spec_names",
    "undescribed_fields", "velocity_limits",
]


# Shared by several nodes: the robot's limits and the paper's safety margin.
ROBOT = (
    ParameterSpec("base_frame", "base_link", "Rover frame all outputs are expressed in."),
    ParameterSpec("max_linear_speed", 0.4, "v_max [m/s]; the paper tested 0.4 and 0.5.",
                  0.0, 2.0),
    ParameterSpec("min_linear_speed", 0.0,
                  "v_min [m/s], at most 0 so a stop is always allowed; 0 forbids reversing.",
                  -1.0, 0.0),
    ParameterSpec("max_angular_speed", 0.5, "omega_max [rad/s], as in the paper.", 0.0, 4.0),
    ParameterSpec("safety_margin", 0.3,
                  "R [m]: margin from borders and obstacle points (0.3 Jackal, 0.4 Husky).",
                  0.0, 2.0),
    ParameterSpec("lane_mode", "centre", "Drive in the whole row or its left or right half.",
                  choices=("centre", "left", "right")),
)

# Every node that dead-reckons (the row detector's obstacle memory, the NMPC's delay
# compensation and lane tracking, the supervisor's distance travelled and collision guard).
MOTION = (
    ParameterSpec("odom_topic", "",
                  "nav_msgs/Odometry of the base (Clearpath Jazzy: platform/odom/filtered): "
                  "the rover's motion comes from it while it is fresh and sane; empty, or "
                  "while it is stalled or broken, from the commands sent."),
    ParameterSpec("odometry_timeout", 0.25,
                  "Odometry older than this [s] is stalled: the commands sent stand in.",
                  0.02, 5.0),
)

CAMERA = (
    ParameterSpec("camera_x", 0.25, "Camera body x in base_link [m].", -5.0, 5.0),
    ParameterSpec("camera_y", 0.0, "Camera body y in base_link [m].", -5.0, 5.0),
    ParameterSpec("camera_z", 0.45, "Camera body z in base_link [m].", -1.0, 5.0),
    ParameterSpec("camera_roll", 0.0, "Camera body roll in base_link [rad].", -3.15, 3.15),
    ParameterSpec("camera_pitch", 0.0, "Camera body pitch in base_link [rad] (down > 0).",
                  -1.58, 1.58),
    ParameterSpec("camera_yaw", 0.0, "Camera body yaw in base_link [rad].", -3.15, 3.15),
    ParameterSpec("camera_frame", "",
                  "Frame the cloud must carry; empty accepts any. Frames ending in "
                  "'optical_frame' get the optical rotation (z forward, x right, y down)."),
    ParameterSpec("use_tf", True,
                  "Take the cloud frame's pose in base_frame from /tf and /tf_static (URDF "
                  "and camera driver) when tf2_ros is installed; a frame tf2 cannot place is "
                  "refused. False, or without tf2_ros, uses the camera_* parameters."),
)


def odometer(values: Mapping[str, Any]) -> Odometer:
    """The Odometer the MOTION parameters describe."""
    return Odometer(OdometryConfig(timeout=float(values["odometry_timeout"])))


def camera_mount(values: Mapping[str, Any]) -> CameraMount:
    """The CAMERA parameters as a CameraMount (metres, radians)."""
    return CameraMount(*(float(values[f"camera_{axis}"])
                         for axis in ("x", "y", "z", "roll", "pitch", "yaw")))


def velocity_limits(values: Mapping[str, Any]) -> VelocityLimits:
    """The ROBOT speed limits as the NMPC's VelocityLimits."""
    return VelocityLimits(float(values["min_linear_speed"]), float(values["max_linear_speed"]),
                          float(values["max_angular_speed"]))


# The body the row NMPC keeps obstacle points off: the target approach's own NMPC declares
# the same parameters, so both plan with the same footprint (config/<robot>.yaml sets both).
FOOTPRINT = ("footprint_circles", "footprint_length", "obstacle_clearance")


def footprint_specs() -> tuple[ParameterSpec, ...]:
    """The FOOTPRINT parameters as the nmpc_controller declares them: names, defaults,
    descriptions and ranges from NmpcConfig."""
    return tuple(spec for spec in dataclass_specs(NmpcConfig) if spec.name in FOOTPRINT)


def planner_config(values: Mapping[str, Any]) -> NmpcConfig:
    """An NmpcConfig from the ROBOT and FOOTPRINT parameters, everything else at the row
    NMPC's defaults: a planner with the robot's limits, R and body. Validated."""
    return build_config(NmpcConfig, {name: values[name] for name in FOOTPRINT}, overrides={
        "limits": velocity_limits(values), "safety_margin": float(values["safety_margin"])})


# The NMPC's lane tracker parameters the row-consistency check of a fit's heading reads, by
# the NMPC controller's names: the supervisor and the fallback declare them too, so one value
# in the robot config's /** serves all three nodes.
TRACKER_PREFIX = "lane_tracking_"
ROW_CONSISTENCY = dataclass_specs(LaneTrackerConfig, prefix=TRACKER_PREFIX, skip=(
    "gain", "outlier_distance", "outlier_limit", "timeout", "restart_evidence_fraction",
    "consistency_hold_distance"))


# The supervisor's coast out of a row also stops on a row direction dead-reckoned further
# than the tracker's hold distance (supervision.coast), so it declares that one too.
ROW_END_HOLD = tuple(spec for spec in dataclass_specs(LaneTrackerConfig, prefix=TRACKER_PREFIX)
                     if spec.name == TRACKER_PREFIX + "consistency_hold_distance")


def consistency_limits(values: Mapping[str, Any]) -> ConsistencyLimits:
    """The lane tracker's row-consistency limits from a node's lane_tracking_* values."""
    return tracker_consistency(build_config(LaneTrackerConfig, values, prefix=TRACKER_PREFIX))
