"""Wrong: treats theta as degrees (cos(radians(theta))), so the cosine is nearly 1 at every angle."""
import math


def steady_state_error(theta, m_hat, psi_m, l, g, kp):
    return psi_m * g * math.cos(math.radians(theta)) / (m_hat * l * kp)


def worst_angle():
    return 0.0
