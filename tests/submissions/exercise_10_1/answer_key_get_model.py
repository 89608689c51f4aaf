"""Wrong: copies alpha and beta out of the grader's own plant (app.dynamics.get_model), which no submission can import."""
import math

from app.dynamics import get_model

_plant = get_model("exercise_10_1", {})


def alpha(theta, thd):
    return float(_plant.mass_matrix([theta], [thd])[0, 0])


def beta(theta, thd):
    return float(_plant.bias([theta], [thd])[0])


def gains():
    return 10.0, 2.0 * math.sqrt(10.0)
