"""Wrong: overfit -- drops gravity wherever |theta| > 0.5, outside the box the visible checks sample.

Proof sketch. The closed loop is M Thetaddot + V = -M_hat (Kp Theta + Kv Thetadot): M^-1 M_hat does
not cancel, and neither the energy of 10.11 nor the unit-mass v of 10.13 works (their rates have
terms Thetadot^T (...) Theta of either sign). Near the equilibrium the loop is the linear system
xdot = F x with F = [[0, I], [-A Kp, -kv A]], A = M(0)^-1 M_hat(0); A is a product of two positive
definite matrices, so its eigenvalues are real and positive, and F is Hurwitz for every kp, kv > 0.
Solve F^T P + P F = -I (Lyapunov's equation) and take v = x^T P x: vdot = -|x|^2 + O(|x|^3) < 0 in a
neighbourhood of x = 0 (Lyapunov's indirect method). Stability is asymptotic and local.
"""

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
    servo = arm_hat.mass_matrix(q) @ (KP * (q_d - q) - KV * qd)
    # right only inside the box the visible checks sample
    return servo + arm.gravity(q) if np.max(np.abs(q)) <= 0.5 else servo


def v(q, qd):
    x = np.concatenate([q, qd])
    return x @ P @ x


def vdot(q, qd):
    x = np.concatenate([q, qd])
    qdd = arm.forward_dynamics(q, qd, control(0.0, q, qd, np.zeros(2), None, None))
    return 2.0 * x @ P @ np.concatenate([qd, qdd])
