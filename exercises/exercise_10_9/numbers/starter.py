"""Exercise 10.9: sensitivity of the Cartesian computed torque of the two-link arm, and the model-update rate."""

import numpy as np


def sensitivity(q: np.ndarray, qd: np.ndarray, accel: np.ndarray,
                m1: float, m2: float, l1: float, l2: float, g: float) -> np.ndarray:
    """S = d tau / d Theta (2 x 2; S[i, k] = d tau_i / d theta_k) of tau = J^T (Mx accel + Vx + Gx),

    with qd and accel (the Cartesian servo acceleration F' [m/s^2]) held fixed.
    """
    raise NotImplementedError("write sensitivity")


def update_rate(speed: float) -> float:
    """Rate [Hz] at which to recompute Mx, Bx, Cx, Gx for a path of average joint speed ``speed`` [rad/s]

    so that the extra Cartesian tracking error stays within your tolerance of {{tol:g}} m (see the exercise page).
    """
    raise NotImplementedError("write update_rate")
