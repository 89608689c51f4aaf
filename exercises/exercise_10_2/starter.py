"""Exercise 10.2: alpha-beta partitioned control of tau = {{v_cross}} theta thd + {{m}} thdd - {{-v_cube}} thd^3 + {{g0}}.

The grader builds tau = alpha * (thdd_d + kv * edot + kp * e) + beta, e = theta_d - theta,
from your functions and runs it on the true system at 1 kHz.
"""

import math


def alpha(theta: float, thd: float) -> float:
    """alpha at the state (theta [rad], thd [rad/s])."""
    raise NotImplementedError("write alpha(theta, thd)")


def beta(theta: float, thd: float) -> float:
    """beta [N m] at the state (theta, thd)."""
    raise NotImplementedError("write beta(theta, thd)")


def gains() -> tuple[float, float]:
    """(kp, kv): critically damped with k_CL = {{k_cl}}."""
    raise NotImplementedError("write gains()")
