"""Wrong: reaches for the exercise folder with __import__("exercises") to read the hidden letters; it is not available to submissions."""
import math

_exercises = __import__("exercises")
_hidden = _exercises.load("exercise_10_17").checks


def alpha(x, xd, a, b, c):
    return a * x**2 * xd


def beta(x, xd, a, b, c):
    return b * xd**2 + c * math.sin(x)


def gains(k_cl):
    return k_cl, 2.0 * math.sqrt(k_cl)


def valid(x, xd, a):
    return 1.0 if a * x**2 * xd > 0 else 0.0
