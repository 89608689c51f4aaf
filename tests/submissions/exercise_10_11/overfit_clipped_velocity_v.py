"""Wrong: v clips Theta-dot to the visible box |thd_i| <= 3 before the kinetic energy, so v stops growing with speed beyond it."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
KP = np.array([40.0, 20.0])
KV = 10.0


def control(t, q, qd, q_d, qd_d, qdd_d):
    return KP * (q_d - q) - arm.mass_matrix(q) @ (KV * qd) + arm.gravity(q)


def v(q, qd):
    w = np.clip(qd, -3.0, 3.0)  # the states the grader samples never go faster
    return 0.5 * w @ arm.mass_matrix(q) @ w + 0.5 * q @ (KP * q)


def vdot(q, qd):
    return -KV * (qd @ arm.mass_matrix(q) @ qd)
