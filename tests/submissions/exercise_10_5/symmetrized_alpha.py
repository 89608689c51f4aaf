"""Wrong: the student 'corrects' the mass matrix to be symmetric before using it as alpha."""

import numpy as np


def alpha(q, qd, m1, l1, m2, l2, v2):
    a, b = m1 * l1**2, m2 * l2**2
    return np.array([[a, b], [b, b]])  # made symmetric, as a mass matrix should be


def beta(q, qd, m1, l1, m2, l2, v2):
    return np.array([m1 * l1 * l2 * qd[0] * qd[1], v2 * qd[1]])


def gains():
    return np.full(2, 100.0), np.full(2, 20.0)


def is_real_system():
    return 0.0


def reason():
    return 3
