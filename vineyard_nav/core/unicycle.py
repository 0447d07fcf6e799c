"""The paper's quaternion unicycle, symbolic for the NMPC and numeric for frame shifts.

The state is x = (x, y, cos(theta/2), sin(theta/2)) in the rover frame of the solve; the inputs
are (v, omega). The half-angle quaternion keeps the dynamics polynomial (no trigonometry in the
NLP graph) and has no wrap-around at +-pi.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

STATE_SIZE = 4
CONTROL_SIZE = 2
# The rover at the origin of its own frame, heading along x: every solve starts here.
ORIGIN_STATE = (0.0, 0.0, 1.0, 0.0)


def quaternion_unicycle(state, control):
    """Right-hand side of the paper's model, for casadi SX or MX symbols."""
    _, _, half_cos, half_sin = state[0], state[1], state[2], state[3]
    linear, angular = control[0], control[1]
    return ca.vertcat(
        linear * (half_cos**2 - half_sin**2),
        linear * (2.0 * half_cos * half_sin),
        -angular * half_sin / 2.0,
        angular * half_cos / 2.0,
    )


def discrete_model(time_step: float, substeps: int = 1) -> ca.Function:
    """One shooting interval integrated with RK4, as an SX function F(x, u) -> x_next.

    Built from SX so that callers on MX graphs (the naive benchmark setup) and SX graphs
    (our setup, expanded) share exactly the same discretisation.
    """
    state = ca.SX.sym("state", STATE_SIZE)
    control = ca.SX.sym("control", CONTROL_SIZE)
    step = time_step / substeps
    current = state
    for _ in range(substeps):
        k1 = quaternion_unicycle(current, control)
        k2 = quaternion_unicycle(current + 0.5 * step * k1, control)
        k3 = quaternion_unicycle(current + 0.5 * step * k2, control)
        k4 = quaternion_unicycle(current + step * k3, control)
        current = current + step / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return ca.Function("unicycle_rk4", [state, control], [current], ["x", "u"], ["x_next"])


def integrate_pose(
    pose: tuple[float, float, float], linear: float, angular: float, duration: float
) -> tuple[float, float, float]:
    """Exact unicycle motion under a constant command (x, y, theta), for frame shifts.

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


def to_frame(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """Express (M, 2) points of a frame in the frame of a pose given in that frame."""
    x, y, theta = pose
    cosine, sine = math.cos(theta), math.sin(theta)
    shifted = np.asarray(points, dtype=float) - np.array([x, y])
    forward = cosine * shifted[:, 0] + sine * shifted[:, 1]
    left = -sine * shifted[:, 0] + cosine * shifted[:, 1]
    return np.column_stack((forward, left))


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
    theta = 2.0 * np.arctan2(quaternion[:, 1], quaternion[:, 0])
    return np.arctan2(np.sin(theta), np.cos(theta))
