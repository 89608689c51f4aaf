"""Wrong: alpha = 2 sqrt(theta) drops the constant 1 of the inertia (2 sqrt(theta) + 1)."""
import math


def alpha(theta, thd):
    return 2.0 * math.sqrt(theta)


def beta(theta, thd):
    return 3.0 * thd**2 - math.sin(theta)


def gains():
    return 10.0, 2.0 * math.sqrt(10.0)
