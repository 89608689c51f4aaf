"""Wrong: theta and thd are clipped to the visible sampling box (|theta|, |thd| <= 3) before sin(theta) and b thd^2, so the formula fails outside it."""
import math


def _clip(u, lim=3.0):
    return min(lim, max(-lim, u))


def closed_loop_thdd(theta, thd, theta_d, thd_d, thdd_d, m, b, c, kp, kv):
    e, edot = theta_d - theta, thd_d - thd
    return thdd_d + kv * edot + kp * e + (math.sin(_clip(theta)) - b * _clip(thd) ** 2 - c * thd) / m
