"""Exercise 10.1: alpha-beta partitioned control of tau = (2 sqrt(theta) + 1) thdd + 3 thd^2 - sin(theta).

Write alpha, beta and gains below. The grader builds the law
tau = alpha * (thdd_d + kv * edot + kp * e) + beta  with e = theta_d - theta
from them and runs it on the true system at 1 kHz.
"""

import math


def alpha(theta: float, thd: float) -> float:
    """The factor alpha in tau = alpha tau' + beta, at the state (theta [rad], thd [rad/s]); theta >= 0."""
    raise NotImplementedError("write alpha(theta, thd)")


def beta(theta: float, thd: float) -> float:
    """The term beta in tau = alpha tau' + beta [N m], at the state (theta, thd)."""
    raise NotImplementedError("write beta(theta, thd)")


def gains() -> tuple[float, float]:
    """(kp, kv) of the servo law tau' = thdd_d + kv edot + kp e: critically damped, k_CL = {{k_cl}}."""
    raise NotImplementedError("write gains()")
