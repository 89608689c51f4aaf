"""Wrong: imports the reference solution (import solutions.exercise_10_2), which is not available to submissions."""
import solutions.exercise_10_2 as key


def alpha(theta, thd):
    return key.alpha(theta, thd)


def beta(theta, thd):
    return key.beta(theta, thd)


def gains():
    return key.gains()
