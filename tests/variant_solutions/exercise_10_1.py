"""Exercise 10.1 answered for the variant whose numbers fill the placeholders (tests/test_variants.py)."""

import math


def alpha(theta, thd):
    return {{m_sqrt}} * math.sqrt(theta) + {{m0}}


def beta(theta, thd):
    return {{v_sq}} * thd**2 - math.sin(theta)


def gains():
    return {{k_cl}}, 2.0 * math.sqrt({{k_cl}})
