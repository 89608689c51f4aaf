"""Exercise 10.3: joint-space computed-torque blocks for the two-link arm of Section 6.7.

The grader builds tau = alpha @ (qdd_d + kv * edot + kp * e) + beta from your functions.
"""

import numpy as np


def alpha(q: np.ndarray, qd: np.ndarray, m1: float, m2: float, l1: float, l2: float, g: float) -> np.ndarray:
    """The 2 x 2 matrix alpha at the state (q, qd) for the given arm."""
    raise NotImplementedError("write alpha")


def beta(q: np.ndarray, qd: np.ndarray, m1: float, m2: float, l1: float, l2: float, g: float) -> np.ndarray:
    """The 2-vector beta [N m] at the state (q, qd) for the given arm."""
    raise NotImplementedError("write beta")


def gains() -> tuple[np.ndarray, np.ndarray]:
    """(kp, kv): diagonals of Kp and Kv, critically damped with k_CL = {{k_cl}}."""
    raise NotImplementedError("write gains")
