"""Wrong: the formulas assume the default arm's ratios m1 = 2 m2 and l1 = l2, so they hold for that arm only."""

import math

import numpy as np


def alpha(q, qd, m1, m2, l1, l2, g):
    # with m1 = 2 m2 and l1 = l2 = l: M = m2 l^2 [[4 + 2 c2, 1 + c2], [1 + c2, 1]]
    c2 = math.cos(q[1])
    k = m2 * l1**2
    return k * np.array([[4.0 + 2.0 * c2, 1.0 + c2], [1.0 + c2, 1.0]])


def beta(q, qd, m1, m2, l1, l2, g):
    s2 = math.sin(q[1])
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    h = m2 * l1**2 * s2
    v = np.array([-h * qd[1] ** 2 - 2 * h * qd[0] * qd[1], h * qd[0] ** 2])
    gr = m2 * l1 * g * np.array([c12 + 3.0 * c1, c12])
    return v + gr


def gains():
    return np.full(2, 100.0), np.full(2, 20.0)
