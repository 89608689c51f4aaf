"""Wrong: alpha = a x^2 (the factor xd of the inertia a x^2 xd is dropped)."""
import math


def alpha(x, xd, a, b, c):
    return a * x**2


def beta(x, xd, a, b, c):
    return b * xd**2 + c * math.sin(x)


def gains(k_cl):
    return k_cl, 2.0 * math.sqrt(k_cl)


def valid(x, xd, a):
    return 1.0 if a * x**2 * xd > 0 else 0.0
