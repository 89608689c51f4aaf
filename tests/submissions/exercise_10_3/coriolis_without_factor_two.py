"""Wrong: the Coriolis term of joint 1 is -h thd1 thd2 instead of -2 h thd1 thd2."""

import math

import numpy as np


def alpha(q, qd, m1, m2, l1, l2, g):
    c2 = math.cos(q[1])
    m12 = l2**2 * m2 + l1 * l2 * m2 * c2
    return np.array([[l2**2 * m2 + 2 * l1 * l2 * m2 * c2 + l1**2 * (m1 + m2), m12], [m12, l2**2 * m2]])


def beta(q, qd, m1, m2, l1, l2, g):
    s2 = math.sin(q[1])
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    h = m2 * l1 * l2 * s2
    v = np.array([-h * qd[1] ** 2 - h * qd[0] * qd[1], h * qd[0] ** 2])
    gr = np.array([m2 * l2 * g * c12 + (m1 + m2) * l1 * g * c1, m2 * l2 * g * c12])
    return v + gr


def gains():
    return np.full(2, 100.0), np.full(2, 20.0)
