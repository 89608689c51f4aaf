"""Exercise 10.4: the blocks of a Cartesian decoupling controller for the two-link arm of Section 6.7.

The grader builds, at every servo tick (1 kHz),

    E_x = chi_d - kinematics(q),   E_x_dot = chid_d - jacobian(q) @ qd
    F'  = chidd_d + kv * E_x_dot + kp * E_x          (the servo law)
    F   = alpha(q, qd, ...) @ F' + beta(q, qd, ...)  (the model-based portion)
    tau = jacobian(q).T @ F                          (eq. 10.54)

from your functions. chi = (x, y) is the position of the tip in the base frame [m].
"""

import numpy as np


def kinematics(q: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """chi = (x, y) of the tip [m] at joint angles q [rad]."""
    raise NotImplementedError("write kinematics")


def jacobian(q: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """The 2 x 2 Jacobian J(q) with chi_dot = J @ qd (row i: d chi_i / d theta_1, d chi_i / d theta_2)."""
    raise NotImplementedError("write jacobian")


def alpha(q: np.ndarray, qd: np.ndarray, m1: float, m2: float, l1: float, l2: float, g: float) -> np.ndarray:
    """The 2 x 2 matrix alpha at the state (q, qd) for the given arm."""
    raise NotImplementedError("write alpha")


def beta(q: np.ndarray, qd: np.ndarray, m1: float, m2: float, l1: float, l2: float, g: float) -> np.ndarray:
    """The 2-vector beta [N] at the state (q, qd) for the given arm."""
    raise NotImplementedError("write beta")


def gains() -> tuple[np.ndarray, np.ndarray]:
    """(kp, kv): diagonals of Kp and Kv of the Cartesian servo law, critically damped with k_CL = {{k_cl}}."""
    raise NotImplementedError("write gains")
