"""The paper's quaternion unicycle, as the CasADi model the NMPC integrates.

The state is x = (x, y, cos(theta/2), sin(theta/2)) in the rover frame of the solve; the inputs
are (v, omega). The half-angle quaternion keeps the dynamics polynomial (no trigonometry in the
NLP graph) and has no wrap-around at +-pi. The numeric side (arcs, frame changes, the
half-angle conversions) is in core.pose.
"""

from __future__ import annotations

import casadi as ca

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
