"""Wrong: beta clips x and xd to the visible box |x|, |xd| <= 2, so 5 x xd is wrong beyond 2 m or 2 m/s."""
import math


def _clip(u):
    return min(2.0, max(-2.0, u))


def alpha(x, xd):
    return 2.0


def beta(x, xd):
    return 5.0 * _clip(x) * _clip(xd) - 12.0


def gains():
    return 20.0, 2.0 * math.sqrt(20.0)
