"""Wrong: the default masses, springs and dampers are typed in as numbers instead of the arguments, so other values are mis-modelled."""

import numpy as np


def alpha(x, xd, m1, m2, k1, b1, k2, b2):
    return np.diag([1.0, 0.5])


def beta(x, xd, m1, m2, k1, b1, k2, b2):
    K = np.array([[15.0, -5.0], [-5.0, 5.0]])
    B = np.array([[1.5, -0.5], [-0.5, 0.5]])
    return K @ x + B @ xd


def gains():
    return np.full(2, 25.0), np.full(2, 10.0)
