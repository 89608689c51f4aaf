"""Exercise 10.16: prove the transpose-Jacobian Cartesian regulator with velocity feedback globally stable.

tau = J(Theta)^T (Kp (X_d - X(Theta)) - Kv J(Theta) Theta-dot) + G(Theta) on the two-link arm.
Write your proof in the comments below; the grader checks the law, your v and vdot on the true arm.
q, qd are arrays of 2 [rad, rad/s]; X = arm.tool_pose(q) [m], J = arm.jacobian(q).
"""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
X_D = np.array([0.5, 0.4])       # the tool's goal [m]
KP = np.array([{{kp:.1f}}, {{kp:.1f}}])    # diagonal of the Cartesian stiffness Kp [N/m]
KV = np.array([{{kv:.1f}}, {{kv:.1f}}])      # diagonal of the Cartesian damping Kv [N s/m]

# Proof:
#


def control(t: float, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
            qdd_d: np.ndarray) -> np.ndarray:
    """The joint torques [N m]. (The grader passes q_d = joint angles that put the tool at X_D.)"""
    raise NotImplementedError("write the control law")


def v(q: np.ndarray, qd: np.ndarray) -> float:
    """Your candidate Lyapunov function: 0 when the arm rests with its tool at X_D, positive elsewhere."""
    raise NotImplementedError("write v")


def vdot(q: np.ndarray, qd: np.ndarray) -> float:
    """dv/dt along the closed loop at the state (q, qd), as a formula."""
    raise NotImplementedError("write vdot")
