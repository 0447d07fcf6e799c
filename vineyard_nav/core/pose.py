"""Planar poses without localisation: angles, unicycle arcs, frame changes and clamps.

Nothing in the package knows where the rover is in the vineyard; what it knows is how far it
moved since some earlier instant, from the commands the wheels received. That motion is a
pose (x, y, theta) of the rover frame now in the rover frame then (x forward, y left), and
every remembered thing (a lane, a target, obstacle points, the previous plan) is carried
into the new frame with it. These helpers are the one place those moves are written, in
plain math and numpy; the NMPC's half-angle state (cos(theta/2), sin(theta/2)) converts
here too, while its symbolic model lives in core.unicycle.
"""

from __future__ import annotations

import math

import numpy as np

Pose = tuple[float, float, float]
# The rover in its own frame: the start of every motion and every plan.
ORIGIN_POSE: Pose = (0.0, 0.0, 0.0)


def wrap_angle(angle: float) -> float:
    """An angle in (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def wrap_angles(angles: np.ndarray) -> np.ndarray:
    """Angles in (-pi, pi], elementwise (the array form of wrap_angle)."""
    angles = np.asarray(angles, dtype=float)
    return np.arctan2(np.sin(angles), np.cos(angles))


def clamp(value: float, low: float, high: float) -> float:
    """value limited to [low, high] (low <= high); a NaN value stays NaN."""
    return min(max(value, low), high)


def integrate_pose(pose: Pose, linear: float, angular: float, duration: float) -> Pose:
    """Exact unicycle motion under a constant command from `pose` for `duration` seconds.

    Uses sin(a)/a-style expressions so that omega -> 0 is not a special case.
    """
    x, y, theta = pose
    turn = angular * duration
    half = 0.5 * turn
    # Chord length of the arc; sinc(half) -> 1 as the turn vanishes.
    sinc = math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0
    chord = linear * duration * sinc
    heading = theta + half
    return x + chord * math.cos(heading), y + chord * math.sin(heading), theta + turn


def compose(first: Pose, second: Pose) -> Pose:
    """The pose reached by moving `second` (given in the frame of `first`) after `first`."""
    x, y, theta = first
    cosine, sine = math.cos(theta), math.sin(theta)
    return (x + cosine * second[0] - sine * second[1],
            y + sine * second[0] + cosine * second[1], theta + second[2])


def to_frame(points: np.ndarray, pose: Pose) -> np.ndarray:
    """(M, 2 or more) points of a frame expressed in the frame of a pose given in that frame.

    Only x and y move; further columns (heights) are kept as they are.
    """
    x, y, theta = pose
    cosine, sine = math.cos(theta), math.sin(theta)
    points = np.asarray(points, dtype=float)
    shifted = points[:, :2] - np.array([x, y])
    forward = cosine * shifted[:, 0] + sine * shifted[:, 1]
    left = -sine * shifted[:, 0] + cosine * shifted[:, 1]
    return np.column_stack((forward, left, points[:, 2:]))


def point_to_frame(x: float, y: float, pose: Pose) -> tuple[float, float]:
    """One point of a frame in the frame of a pose given in it (to_frame for a single point)."""
    cosine, sine = math.cos(pose[2]), math.sin(pose[2])
    shifted_x, shifted_y = x - pose[0], y - pose[1]
    return cosine * shifted_x + sine * shifted_y, -sine * shifted_x + cosine * shifted_y


def half_angle_state(pose: Pose) -> tuple[float, float, float, float]:
    """The NMPC state (x, y, cos(theta/2), sin(theta/2)) of a pose."""
    x, y, theta = pose
    return x, y, math.cos(theta / 2), math.sin(theta / 2)


def pose_of_state(state: np.ndarray) -> Pose:
    """The pose (x, y, theta) of one NMPC state; theta keeps the quaternion's branch."""
    return float(state[0]), float(state[1]), 2.0 * math.atan2(state[3], state[2])


def rotate_half_angle(quaternion: np.ndarray, angle: float) -> np.ndarray:
    """Turn (N, 2) half-angle quaternions (cos, sin) by -angle, keeping their sign branch.

    Rotating the quaternion itself (instead of converting to theta and back) keeps the warm
    start continuous when the predicted heading crosses +-pi.
    """
    half = 0.5 * angle
    cosine, sine = math.cos(half), math.sin(half)
    return np.column_stack(
        (
            quaternion[:, 0] * cosine + quaternion[:, 1] * sine,
            quaternion[:, 1] * cosine - quaternion[:, 0] * sine,
        )
    )


def heading_of(quaternion: np.ndarray) -> np.ndarray:
    """Heading theta of (N, 2) half-angle quaternions, wrapped to (-pi, pi]."""
    return wrap_angles(2.0 * np.arctan2(quaternion[:, 1], quaternion[:, 0]))
