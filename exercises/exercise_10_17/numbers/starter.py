"""Exercise 10.17 for your system: f = {{a}} x^2 xd xdd {{b:+g}} xd^2 + {{c}} sin(x).

The grader builds f = alpha * (xdd_d + kv * edot + kp * e) + beta, e = x_d - x, from your
functions and runs it on your system at 1 kHz.
"""

import math


def alpha(x: float, xd: float) -> float:
    """alpha at the state (x, xd)."""
    raise NotImplementedError("write alpha(x, xd)")


def beta(x: float, xd: float) -> float:
    """beta at the state (x, xd)."""
    raise NotImplementedError("write beta(x, xd)")


def gains() -> tuple[float, float]:
    """(kp, kv), critically damped with closed-loop stiffness k_CL = {{k_cl}}."""
    raise NotImplementedError("write gains()")


def valid(x: float, xd: float) -> float:
    """1.0 where the design is valid (see the statement), 0.0 elsewhere."""
    raise NotImplementedError("write valid(x, xd)")
