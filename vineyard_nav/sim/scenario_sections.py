"""Scenario sections for the rover's proprioception, its navigation sensor, people and the
block layout; `Scenario` (sim/scenario.py) holds one field per section.

They live beside scenario.py rather than in it so the scenario module stays a readable size;
the same rules apply: every field has a default, and every value is checked when the
dataclass is built so a typo fails with the field's dotted path.
"""

from __future__ import annotations

from dataclasses import dataclass


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


@dataclass(frozen=True)
class OdometrySettings:
    """Wheel odometry as a Clearpath base reports it on platform/odom/filtered.

    The scale errors are what a factory-calibrated base keeps (wheel radius, tyre wear);
    turn_slip is the skid-steer's extra over-report of rotation per rad/s of turn rate (its
    wheels slide sideways in a turn, so the encoders see more rotation than the body makes).
    The noises are the standard deviations of the reported twist at 50 Hz; the yaw-rate bias
    is a random walk, as a gyro's is.
    """

    enabled: bool = True
    linear_scale_error: float = 0.015
    yaw_rate_scale_error: float = 0.02
    turn_slip: float = 0.08
    linear_noise: float = 0.01
    yaw_rate_noise: float = 0.01
    yaw_rate_bias_walk: float = 0.0002
    initial_yaw_rate_bias: float = 0.0

    def __post_init__(self) -> None:
        _require(abs(self.linear_scale_error) <= 0.2,
                 "odometry.linear_scale_error must be within +-0.2")
        _require(abs(self.yaw_rate_scale_error) <= 0.3,
                 "odometry.yaw_rate_scale_error must be within +-0.3")
        _require(0.0 <= self.turn_slip <= 1.0, "odometry.turn_slip must be in [0, 1] s/rad")
        _require(0.0 <= self.linear_noise <= 0.5, "odometry.linear_noise must be in [0, 0.5]")
        _require(0.0 <= self.yaw_rate_noise <= 0.5,
                 "odometry.yaw_rate_noise must be in [0, 0.5]")
        _require(0.0 <= self.yaw_rate_bias_walk <= 0.01,
                 "odometry.yaw_rate_bias_walk must be in [0, 0.01] rad/s per sqrt(s)")
        _require(abs(self.initial_yaw_rate_bias) <= 0.1,
                 "odometry.initial_yaw_rate_bias must be within +-0.1 rad/s")
