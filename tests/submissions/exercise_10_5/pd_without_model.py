"""Wrong: an independent-joint PD (alpha = unit inertia, beta = 0): no model-based portion."""

import numpy as np


def alpha(q, qd, m1, l1, m2, l2, v2):
    a, b = m1 * l1**2, m2 * l2**2
    return np.eye(2)


def beta(q, qd, m1, l1, m2, l2, v2):
    return np.zeros(2)


def gains():
    return np.full(2, 100.0), np.full(2, 20.0)


def is_real_system():
    return 0.0


def reason():
    return 3
