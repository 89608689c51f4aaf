"""Wrong: writes the rest condition per unit mass and without the lever arm: e = g cos(theta) / kp."""
import math


def steady_state_error(theta, m, l, g, kp):
    return g * math.cos(theta) / kp
