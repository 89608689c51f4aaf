"""Exercise 10.15 answered for the variant whose numbers fill the placeholders (tests/test_variants.py)."""

import math


def steady_state_error(theta):
    return {{m}} * {{l}} * 9.81 * math.cos(theta) / {{kp}}
