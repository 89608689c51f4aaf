"""Exercise 10.10 answered for the variant whose numbers fill the placeholders (tests/test_variants.py)."""

import math


def alpha(x, xd):
    return {{m}}


def beta(x, xd):
    return {{v_cross}} * x * xd + {{g0}}


def gains():
    return {{k_cl}}, 2.0 * math.sqrt({{k_cl}})
