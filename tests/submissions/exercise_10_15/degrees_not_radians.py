"""Wrong: takes the resting angle as degrees, cos(radians(theta)), so the cosine is nearly 1 and the error barely depends on theta."""
import math


def steady_state_error(theta, m, l, g, kp):
    return m * l * g * math.cos(math.radians(theta)) / kp
