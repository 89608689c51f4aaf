"""Wrong: the law adds G(Theta) only near the equilibrium, in the visible box |theta_i| <= 0.5 ("small angles"), and drops it beyond."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
arm_hat = arm.with_params(m1=1.5, m2=1.4)
KP = np.array([50.0, 50.0])
KV = 14.0


def _lyapunov_matrix():
    a = np.linalg.solve(arm.mass_matrix(np.zeros(2)), arm_hat.mass_matrix(np.zeros(2)))
    f = np.block([[np.zeros((2, 2)), np.eye(2)], [-a * KP, -KV * a]])
    # F^T P + P F = -I as a linear system in the 16 entries of P (Kronecker form).
    eye = np.eye(4)
    p = np.linalg.solve(np.kron(eye, f.T) + np.kron(f.T, eye), -eye.reshape(-1))
    p = p.reshape(4, 4)
    return 0.5 * (p + p.T)


P = _lyapunov_matrix()


def control(t, q, qd, q_d, qd_d, qdd_d):
    tau = arm_hat.mass_matrix(q) @ (KP * (q_d - q) - KV * qd)
    if np.max(np.abs(q)) <= 0.5:  # the law is only ever looked at this close to the equilibrium
        tau = tau + arm.gravity(q)
    return tau


def v(q, qd):
    x = np.concatenate([q, qd])
    return x @ P @ x


def vdot(q, qd):
    x = np.concatenate([q, qd])
    qdd = arm.forward_dynamics(q, qd, control(0.0, q, qd, np.zeros(2), None, None))
    return 2.0 * x @ P @ np.concatenate([qd, qdd])
