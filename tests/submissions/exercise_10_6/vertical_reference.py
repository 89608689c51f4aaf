"""Wrong: measures theta from the vertical, so sin(theta) stands where cos(theta) belongs and the worst angle is given as pi/2."""
import math


def steady_state_error(theta, m_hat, psi_m, l, g, kp):
    return psi_m * g * math.sin(theta) / (m_hat * l * kp)


def worst_angle():
    return math.pi / 2
