"""Exercise 10.17 answered for the variant whose numbers fill the placeholders (tests/test_variants.py)."""

import math


def alpha(x, xd):
    return {{a}} * x**2 * xd


def beta(x, xd):
    return {{b}} * xd**2 + {{c}} * math.sin(x)


def gains():
    return {{k_cl}}, 2.0 * math.sqrt({{k_cl}})


def valid(x, xd):
    return 1.0 if {{a}} * x**2 * xd > 0 else 0.0
