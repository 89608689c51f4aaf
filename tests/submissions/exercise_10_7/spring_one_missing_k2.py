"""Wrong: mass 1 feels only k1 (K = [[k1, -k2], [-k2, k2]]): the coupling spring's pull on mass 1 from its own motion is forgotten."""

import numpy as np


def alpha(x, xd, m1, m2, k1, b1, k2, b2):
    return np.diag([m1, m2])


def beta(x, xd, m1, m2, k1, b1, k2, b2):
    K = np.array([[k1, -k2], [-k2, k2]])
    B = np.array([[b1 + b2, -b2], [-b2, b2]])
    return K @ x + B @ xd


def gains():
    return np.full(2, 25.0), np.full(2, 10.0)
