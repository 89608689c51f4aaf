"""Exercise 10.6 answered for the variant whose numbers fill the placeholders (tests/test_variants.py)."""

import math


def steady_state_error(theta):
    return ({{m}} - {{m_hat}}) * 9.81 * math.cos(theta) / ({{m_hat}} * {{l}} * {{kp}})


def worst_angle():
    return 0.0
