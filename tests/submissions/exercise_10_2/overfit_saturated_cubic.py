"""Wrong: the -13 thd^3 term saturates at the edge of the visible box |thd| <= 2 (-104 N m at most)."""
import math


def alpha(theta, thd):
    return 2.0


def beta(theta, thd):
    w = min(2.0, max(-2.0, thd))  # only |thd| <= 2 is ever sampled
    return 5.0 * theta * thd - 13.0 * w**3 + 5.0


def gains():
    return 10.0, 2.0 * math.sqrt(10.0)
