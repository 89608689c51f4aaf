"""Exercise 10.8: sensitivity of the computed torque of the two-link arm, and the model-update rate."""

import numpy as np


def sensitivity(q: np.ndarray, qd: np.ndarray, accel: np.ndarray,
                m1: float, m2: float, l1: float, l2: float, g: float) -> np.ndarray:
    """S = d tau / d Theta (2 x 2; S[i, k] = d tau_i / d theta_k) of tau = M(q) accel + V(q, qd) + G(q),

    with qd and accel (the servo acceleration tau') held fixed.
    """
    raise NotImplementedError("write sensitivity")


def update_rate(speed: float) -> float:
    """Rate [Hz] at which to recompute M, B, C, G for a path of average joint speed ``speed`` [rad/s]

    so that the extra tracking error stays within your tolerance of {{tol:g}} rad (see the exercise page).
    """
    raise NotImplementedError("write update_rate")
