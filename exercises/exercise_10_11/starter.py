"""Exercise 10.11: prove tau = -Kp Theta - M(Theta) Kv Theta-dot + G(Theta) asymptotically stable.

Write your proof in the comments below (or hand it in separately); the grader checks the law,
your Lyapunov function v and its rate vdot on the true arm. q, qd are arrays of 2 [rad, rad/s].
"""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)  # arm.mass_matrix(q), arm.gravity(q), ...
KP = np.array([{{kp1:.1f}}, {{kp2:.1f}}])  # diagonal of Kp [N m/rad]
KV = {{kv:.1f}}                    # Kv = KV * I [1/s]

# Proof:
#


def control(t: float, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
            qdd_d: np.ndarray) -> np.ndarray:
    """The joint torques [N m]; the grader's set point is q_d = 0 (you may use E = q_d - q)."""
    raise NotImplementedError("write the control law")


def v(q: np.ndarray, qd: np.ndarray) -> float:
    """Your candidate Lyapunov function: 0 at q = qd = 0, positive elsewhere."""
    raise NotImplementedError("write v")


def vdot(q: np.ndarray, qd: np.ndarray) -> float:
    """dv/dt along the closed loop at the state (q, qd), as a formula."""
    raise NotImplementedError("write vdot")
