"""Wrong: Kp and Kv swapped in the law (-M [Kv Theta + Kp Theta-dot] + G, i.e. 14 on the angle, 50 on the rate): overdamped and slow."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
KP = np.array([50.0, 50.0])
KV = 14.0


def control(t, q, qd, q_d, qd_d, qdd_d):
    return arm.mass_matrix(q) @ (KV * (q_d - q) - KP * qd) + arm.gravity(q)


def v(q, qd):
    return 0.5 * qd @ qd + 0.5 * q @ (KP * q)


def vdot(q, qd):
    return -KV * (qd @ qd) - qd @ np.linalg.solve(arm.mass_matrix(q), arm.velocity_terms(q, qd))
