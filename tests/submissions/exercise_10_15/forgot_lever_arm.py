"""Wrong: e = m g cos(theta) / kp: the weight's lever arm l is forgotten (right only when l = 1)."""
import math


def steady_state_error(theta, m, l, g, kp):
    return m * g * math.cos(theta) / kp
