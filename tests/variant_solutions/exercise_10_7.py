# on top of the reference solution: only the gains depend on this exercise's variant numbers
"""The gains for the variant whose numbers fill the placeholders (tests/test_variants.py)."""

import math

import numpy as np


def gains():
    return np.full(2, {{k_cl}}), np.full(2, 2.0 * math.sqrt({{k_cl}}))
