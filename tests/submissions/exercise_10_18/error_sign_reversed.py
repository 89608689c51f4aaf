"""Wrong: the errors are taken as e = theta - theta_d and edot = thd - thd_d, so both servo terms have the wrong sign."""
import math


def closed_loop_thdd(theta, thd, theta_d, thd_d, thdd_d, m, b, c, kp, kv):
    e, edot = theta - theta_d, thd - thd_d
    return thdd_d + kv * edot + kp * e + (math.sin(theta) - b * thd**2 - c * thd) / m
