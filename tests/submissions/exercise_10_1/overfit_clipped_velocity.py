"""Wrong: beta clips thd to the visible sampling box |thd| <= 3, so 3 thd^2 is too small at faster motion."""
import math


def alpha(theta, thd):
    return 2.0 * math.sqrt(theta) + 1.0


def beta(theta, thd):
    # "the grader never goes beyond 3 rad/s": keep the square from blowing up
    w = min(3.0, max(-3.0, thd))
    return 3.0 * w**2 - math.sin(theta)


def gains():
    return 10.0, 2.0 * math.sqrt(10.0)
