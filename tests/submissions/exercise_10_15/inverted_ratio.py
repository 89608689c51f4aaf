"""Wrong: solves kp e = m l g cos(theta) upside down, e = kp / (m l g cos(theta))."""
import math


def steady_state_error(theta, m, l, g, kp):
    return kp / (m * l * g * math.cos(theta))
