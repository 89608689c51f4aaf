"""Wrong: alpha = 1/2 (divides by the mass 2 instead of multiplying by it)."""
import math


def alpha(x, xd):
    return 0.5


def beta(x, xd):
    return 5.0 * x * xd - 12.0


def gains():
    return 20.0, 2.0 * math.sqrt(20.0)
