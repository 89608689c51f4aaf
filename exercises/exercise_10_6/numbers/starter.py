"""Exercise 10.6 for your arm: m = {{m}} kg, estimate m_hat = {{m_hat}} kg, l = {{l}} m, kp = {{kp}} 1/s^2, g = 9.81 m/s^2."""

import math


def steady_state_error(theta: float) -> float:
    """e = theta_d - theta once your arm rests at angle theta [rad]."""
    raise NotImplementedError("write steady_state_error")


def worst_angle() -> float:
    """An arm angle theta [rad] where |e| is largest."""
    raise NotImplementedError("write worst_angle")
