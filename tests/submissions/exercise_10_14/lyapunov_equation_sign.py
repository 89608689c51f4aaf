"""Wrong: P solves F^T P + P F = +I (sign slip in Lyapunov's equation), so v = x^T P x is negative definite and rises toward 0."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
arm_hat = arm.with_params(m1=1.5, m2=1.4)
KP = np.array([50.0, 50.0])
KV = 14.0


def _lyapunov_matrix():
    a = np.linalg.solve(arm.mass_matrix(np.zeros(2)), arm_hat.mass_matrix(np.zeros(2)))
    f = np.block([[np.zeros((2, 2)), np.eye(2)], [-a * KP, -KV * a]])
    # F^T P + P F = I as a linear system in the 16 entries of P (Kronecker form).
    eye = np.eye(4)
    p = np.linalg.solve(np.kron(eye, f.T) + np.kron(f.T, eye), eye.reshape(-1))
    p = p.reshape(4, 4)
    return 0.5 * (p + p.T)


P = _lyapunov_matrix()


def control(t, q, qd, q_d, qd_d, qdd_d):
    return arm_hat.mass_matrix(q) @ (KP * (q_d - q) - KV * qd) + arm.gravity(q)


def v(q, qd):
    x = np.concatenate([q, qd])
    return x @ P @ x


def vdot(q, qd):
    x = np.concatenate([q, qd])
    qdd = arm.forward_dynamics(q, qd, control(0.0, q, qd, np.zeros(2), None, None))
    return 2.0 * x @ P @ np.concatenate([qd, qdd])
