"""Exercise 10.5: a trajectory-following controller for a posed two-joint system, and a question.

The grader builds tau = alpha @ (qdd_d + kv * edot + kp * e) + beta from your functions.
"""

import numpy as np


def alpha(q: np.ndarray, qd: np.ndarray, m1: float, l1: float, m2: float, l2: float, v2: float) -> np.ndarray:
    """The 2 x 2 matrix alpha at the state (q, qd)."""
    raise NotImplementedError("write alpha")


def beta(q: np.ndarray, qd: np.ndarray, m1: float, l1: float, m2: float, l2: float, v2: float) -> np.ndarray:
    """The 2-vector beta [N m] at the state (q, qd)."""
    raise NotImplementedError("write beta")


def gains() -> tuple[np.ndarray, np.ndarray]:
    """(kp, kv): diagonals of Kp and Kv, critically damped with k_CL = 100."""
    raise NotImplementedError("write gains")


def is_real_system() -> float:
    """1.0 if these equations could describe a real mechanism, 0.0 if they cannot."""
    raise NotImplementedError("answer the question")


def reason() -> int:
    """The number of the reason (from the list on the exercise page) that supports your answer."""
    raise NotImplementedError("pick a reason")
