"""Wrong: v = |x|^2 = |Theta|^2 + |Theta-dot|^2 (P = I instead of solving Lyapunov's equation): its rate has a sign-indefinite cross term."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
arm_hat = arm.with_params(m1=1.5, m2=1.4)
KP = np.array([50.0, 50.0])
KV = 14.0


def control(t, q, qd, q_d, qd_d, qdd_d):
    return arm_hat.mass_matrix(q) @ (KP * (q_d - q) - KV * qd) + arm.gravity(q)


def v(q, qd):
    x = np.concatenate([q, qd])
    return x @ x


def vdot(q, qd):
    x = np.concatenate([q, qd])
    qdd = arm.forward_dynamics(q, qd, control(0.0, q, qd, np.zeros(2), None, None))
    return 2.0 * x @ np.concatenate([qd, qdd])
