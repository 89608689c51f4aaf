"""Exercise 10.10: control of f = {{v_cross}} x xd + {{m}} xdd - {{-g0}}, critically damped with closed-loop stiffness {{k_cl}}.

The grader builds f = alpha * (xdd_d + kv * edot + kp * e) + beta, e = x_d - x, from your
functions and runs it on the true system at 1 kHz.
"""

import math


def alpha(x: float, xd: float) -> float:
    """alpha [kg] at the state (x [m], xd [m/s])."""
    raise NotImplementedError("write alpha(x, xd)")


def beta(x: float, xd: float) -> float:
    """beta [N] at the state (x, xd)."""
    raise NotImplementedError("write beta(x, xd)")


def gains() -> tuple[float, float]:
    """(kp, kv) for closed-loop stiffness {{k_cl}}, critically damped."""
    raise NotImplementedError("write gains()")
