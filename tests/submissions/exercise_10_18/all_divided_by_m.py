"""Wrong: divides the whole right-hand side by m, the servo terms thdd_d + kv edot + kp e included (as if alpha were 1, not m)."""
import math


def closed_loop_thdd(theta, thd, theta_d, thd_d, thdd_d, m, b, c, kp, kv):
    e, edot = theta_d - theta, thd_d - thd
    return (thdd_d + kv * edot + kp * e + math.sin(theta) - b * thd**2 - c * thd) / m
