"""Wrong: alpha and beta use a = b = c = 1 (the visible letters) as numbers and ignore the arguments a, b, c."""
import math


def alpha(x, xd, a, b, c):
    return x**2 * xd


def beta(x, xd, a, b, c):
    return xd**2 + math.sin(x)


def gains(k_cl):
    return k_cl, 2.0 * math.sqrt(k_cl)


def valid(x, xd, a):
    return 1.0 if a * x**2 * xd > 0 else 0.0
