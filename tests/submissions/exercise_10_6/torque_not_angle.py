"""Wrong: returns the torque mismatch psi_m l g cos(theta), not the angle error it causes (the division by m_hat l^2 kp is missing)."""
import math


def steady_state_error(theta, m_hat, psi_m, l, g, kp):
    return psi_m * l * g * math.cos(theta)


def worst_angle():
    return 0.0
