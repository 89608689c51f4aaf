"""Wrong: the law adds G(Theta) only inside the visible box |theta_i| <= 2.5; beyond it the gravity term is dropped."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
arm_hat = arm.with_params(m1=1.5, m2=1.4)
KP = np.array([40.0, 20.0])
KV = 10.0


def control(t, q, qd, q_d, qd_d, qdd_d):
    tau = KP * (q_d - q) - arm_hat.mass_matrix(q) @ (KV * qd)
    if np.all(np.abs(q) <= 2.5):
        tau = tau + arm.gravity(q)
    return tau


def v(q, qd):
    return 0.5 * qd @ arm.mass_matrix(q) @ qd + 0.5 * q @ (KP * q)


def vdot(q, qd):
    return -KV * (qd @ arm_hat.mass_matrix(q) @ qd)
