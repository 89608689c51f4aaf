"""Wrong: imports get_model from lab to read the plant's M, V, G; lab holds only the arm classes, not the exercise plants."""

import numpy as np

from lab import get_model


def alpha(x, xd, m1, m2, k1, b1, k2, b2):
    plant = get_model("two_mass_system", dict(m1=m1, m2=m2, k1=k1, b1=b1, k2=k2, b2=b2))
    return plant.mass_matrix(x, xd)


def beta(x, xd, m1, m2, k1, b1, k2, b2):
    plant = get_model("two_mass_system", dict(m1=m1, m2=m2, k1=k1, b1=b1, k2=k2, b2=b2))
    return plant.bias(x, xd)


def gains():
    return np.full(2, 25.0), np.full(2, 10.0)
