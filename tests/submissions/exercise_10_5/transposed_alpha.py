"""Wrong: alpha is M transposed ([[m1 l1^2, m2 l2^2], [0, m2 l2^2]]): the thdd1 coefficient of tau2 put in row 1."""

import numpy as np


def alpha(q, qd, m1, l1, m2, l2, v2):
    a, b = m1 * l1**2, m2 * l2**2
    return np.array([[a, b], [0.0, b]])


def beta(q, qd, m1, l1, m2, l2, v2):
    return np.array([m1 * l1 * l2 * qd[0] * qd[1], v2 * qd[1]])


def gains():
    return np.full(2, 100.0), np.full(2, 20.0)


def is_real_system():
    return 0.0


def reason():
    return 3
