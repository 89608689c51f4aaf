"""Exercise 10.18 for your numbers: closed loop of tau = {{m}} thdd {{b:+g}} thd^2 {{c:+g}} thd under
tau = {{m}} [thdd_d + {{kv}} edot + {{kp}} e] + sin(theta)."""

import math


def closed_loop_thdd(theta: float, thd: float, theta_d: float, thd_d: float, thdd_d: float) -> float:
    """The closed-loop acceleration thdd [rad/s^2]."""
    raise NotImplementedError("write closed_loop_thdd")
