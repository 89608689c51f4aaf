"""Exercise 10.2 answered for the variant whose numbers fill the placeholders (tests/test_variants.py)."""

import math


def alpha(theta, thd):
    return {{m}}


def beta(theta, thd):
    return {{v_cross}} * theta * thd + {{v_cube}} * thd**3 + {{g0}}


def gains():
    return {{k_cl}}, 2.0 * math.sqrt({{k_cl}})
