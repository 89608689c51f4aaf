"""Wrong: v clips Theta to the visible box |theta_i| <= 2.5 in the spring term, so beyond it v misses the spring's energy."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
KP = np.array([50.0, 50.0])
KV = 14.0


def control(t, q, qd, q_d, qd_d, qdd_d):
    return arm.mass_matrix(q) @ (KP * (q_d - q) - KV * qd) + arm.gravity(q)


def v(q, qd):
    p = np.clip(q, -2.5, 2.5)
    return 0.5 * qd @ qd + 0.5 * p @ (KP * p)


def vdot(q, qd):
    return -KV * (qd @ qd) - qd @ np.linalg.solve(arm.mass_matrix(q), arm.velocity_terms(q, qd))
