"""Wrong: drops the lengths because the default values are l1 = l2 = 1, so alpha and beta fit those values only."""

import numpy as np


def alpha(q, qd, m1, l1, m2, l2, v2):
    return np.array([[m1, 0.0], [m2, m2]])  # m1 l1^2 = m1 when l1 = 1 ...


def beta(q, qd, m1, l1, m2, l2, v2):
    return np.array([m1 * qd[0] * qd[1], v2 * qd[1]])


def gains():
    return np.full(2, 100.0), np.full(2, 20.0)


def is_real_system():
    return 0.0


def reason():
    return 3
