"""Exercise 10.18 answered for the variant whose numbers fill the placeholders (tests/test_variants.py)."""

import math


def closed_loop_thdd(theta, thd, theta_d, thd_d, thdd_d):
    e, edot = theta_d - theta, thd_d - thd
    return thdd_d + {{kv}} * edot + {{kp}} * e + (math.sin(theta) - ({{b}}) * thd**2 - {{c}} * thd) / {{m}}
