"""Exercise 10.15 for your arm: tau = {{kp}} E - {{kv}} thetadot on a one-link arm with m = {{m}} kg, l = {{l}} m, g = 9.81 m/s^2.

Write the stability proof in comments here; the grader checks the steady-state error only.
"""

import math


def steady_state_error(theta: float) -> float:
    """e = theta_d - theta [rad] once your arm rests at angle theta."""
    raise NotImplementedError("write steady_state_error")
