"""Returns everything but a finite float vector of the right length.

(Except ``bools``: a bool counts as 1.0 / 0.0, for yes/no functions; see
test_bools_count_as_zero_and_one.)
"""
import numpy as np


def nan():
    return np.array([0.0, float("nan"), 0.0])


def inf():
    return np.array([0.0, 0.0, float("-inf")])


def wrong_shape():
    return np.zeros(4)


def matrix():
    return np.zeros((3, 3))


def string():
    return "1.0, 2.0, 3.0"


def numeric_strings():
    return ["1.0", "2.0", "3.0"]


def none():
    return None


def dict_():
    return {"tau": [1.0, 2.0, 3.0]}


def huge():
    return np.zeros(10**7)


def huge_list():
    return [0.0] * (10**7)


def complex_():
    return np.array([1j, 0, 0])


class Sneaky:
    def __array__(self, dtype=None, copy=None):
        raise RuntimeError("no array for you")


def sneaky():
    return Sneaky()


def bools():
    return np.array([True, False, True])


def ragged():
    return [[1.0], [2.0, 3.0]]
