"""Wrong on purpose: the spring term is +Kp Theta (pushes away from the equilibrium) instead of -Kp Theta."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
KP = np.array([40.0, 20.0])
KV = 10.0


def control(t, q, qd, q_d, qd_d, qdd_d):
    return KP * (q - q_d) - arm.mass_matrix(q) @ (KV * qd) + arm.gravity(q)


def v(q, qd):
    return 0.5 * qd @ arm.mass_matrix(q) @ qd + 0.5 * q @ (KP * q)


def vdot(q, qd):
    return -KV * (qd @ arm.mass_matrix(q) @ qd)
