"""Wheel odometry with the errors a real base has: scale, skid-steer slip, noise and drift.

The navigation stack is position-agnostic, but a supervisor that checks progress or a
headland turn that counts metres needs the odometry a Clearpath Jackal or Husky publishes,
and that odometry drifts: the linear speed reads a little high, a skid-steer over-reports
rotation the harder it turns, the gyro's bias wanders. The model takes the rover's true body
velocities of each physics step and integrates the measured twist into an `odom` frame that
starts at zero, planar as robot_localization's two_d_mode is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vineyard_nav.sim.scenario_sections import OdometrySettings

# The noises in OdometrySettings are per sample at this period; other periods rescale them
# so the integrated pose error does not depend on the physics rate.
REFERENCE_PERIOD = 0.02
# A base standing still sees no encoder ticks: below this speed no linear noise is added.
STANDSTILL_SPEED = 1e-4
# Covariance of what a planar odometry does not estimate (z, roll, pitch and their rates).
UNOBSERVED_VARIANCE = 1e6
# The reported pose uncertainty: a floor, a share of the distance driven and of the angle
# turned, as a filter without absolute fixes lets it grow.
POSITION_FLOOR = 0.005
POSITION_PER_METRE = 0.02
YAW_FLOOR = 0.01
YAW_PER_RADIAN = 0.05
LATERAL_SPEED_VARIANCE = 1e-4


@dataclass(frozen=True)
class OdometrySample:
    """One odometry message's content: pose in `odom`, twist in base_link, covariances as
    the row-major 6x6 arrays of nav_msgs/Odometry (x, y, z, roll, pitch, yaw)."""

    time: float
    x: float
    y: float
    yaw: float
    linear: float
    angular: float
    pose_covariance: tuple[float, ...]
    twist_covariance: tuple[float, ...]

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)


def _diagonal(values: tuple[float, ...]) -> tuple[float, ...]:
    matrix = np.zeros((6, 6))
    np.fill_diagonal(matrix, values)
    return tuple(float(value) for value in matrix.reshape(-1))


class WheelOdometry:
    """Measured twist and integrated pose from true body velocities; seeded, so one seed and
    one trajectory give one odometry."""

    def __init__(self, settings: OdometrySettings | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.settings = settings or OdometrySettings()
        self.rng = rng or np.random.default_rng(0)
        self.reset()

    def reset(self, time: float = 0.0) -> None:
        """Back to the origin of `odom`, at rest, with the initial bias."""
        self.x = self.y = self.yaw = 0.0
        self.yaw_rate_bias = self.settings.initial_yaw_rate_bias
        self.distance = 0.0
        self.rotation = 0.0
        self.started = time
        self.sample = self._sample(time, 0.0, 0.0)

    def measure(self, linear: float, angular: float, dt: float) -> tuple[float, float]:
        """The twist the base reports for true body velocities held over dt."""
        settings = self.settings
        noise_scale = math.sqrt(REFERENCE_PERIOD / dt)
        self.yaw_rate_bias += settings.yaw_rate_bias_walk * math.sqrt(dt) * float(
            self.rng.standard_normal())
        linear_noise, angular_noise = self.rng.standard_normal(2)
        measured_linear = linear * (1.0 + settings.linear_scale_error)
        if abs(linear) > STANDSTILL_SPEED:
            measured_linear += settings.linear_noise * noise_scale * float(linear_noise)
        slip = settings.yaw_rate_scale_error + settings.turn_slip * abs(angular)
        measured_angular = (angular * (1.0 + slip) + self.yaw_rate_bias
                            + settings.yaw_rate_noise * noise_scale * float(angular_noise))
        return measured_linear, measured_angular

    def update(self, linear: float, angular: float, dt: float, time: float) -> OdometrySample:
        """Advance by one physics step of true mean body velocities (m/s, rad/s) ending at
        `time`; returns the new sample (also kept as `sample`)."""
        if dt <= 0.0:
            raise ValueError("dt must be positive")
        measured_linear, measured_angular = self.measure(linear, angular, dt)
        heading = self.yaw + 0.5 * measured_angular * dt
        self.x += measured_linear * dt * math.cos(heading)
        self.y += measured_linear * dt * math.sin(heading)
        self.yaw = math.remainder(self.yaw + measured_angular * dt, 2.0 * math.pi)
        self.distance += abs(measured_linear) * dt
        self.rotation += abs(measured_angular) * dt
        self.sample = self._sample(time, measured_linear, measured_angular)
        return self.sample

    def _sample(self, time: float, linear: float, angular: float) -> OdometrySample:
        settings = self.settings
        elapsed = max(0.0, time - self.started)
        position = POSITION_FLOOR + POSITION_PER_METRE * self.distance
        yaw_variance = ((YAW_FLOOR + YAW_PER_RADIAN * self.rotation) ** 2
                        + settings.yaw_rate_bias_walk**2 * elapsed**3 / 3.0)
        pose = _diagonal((position**2, position**2, UNOBSERVED_VARIANCE, UNOBSERVED_VARIANCE,
                          UNOBSERVED_VARIANCE, yaw_variance))
        twist = _diagonal((settings.linear_noise**2 + 1e-6, LATERAL_SPEED_VARIANCE,
                           UNOBSERVED_VARIANCE, UNOBSERVED_VARIANCE, UNOBSERVED_VARIANCE,
                           settings.yaw_rate_noise**2 + 1e-6))
        return OdometrySample(time, self.x, self.y, self.yaw, linear, angular, pose, twist)
