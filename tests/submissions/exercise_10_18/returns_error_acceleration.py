"""Wrong: returns the error's acceleration edd = thdd_d - thdd (the right-hand side of the error equation) instead of thdd."""
import math


def closed_loop_thdd(theta, thd, theta_d, thd_d, thdd_d, m, b, c, kp, kv):
    e, edot = theta_d - theta, thd_d - thd
    # edd + kv edot + kp e = (b thd^2 + c thd - sin(theta)) / m
    return (b * thd**2 + c * thd - math.sin(theta)) / m - kv * edot - kp * e
