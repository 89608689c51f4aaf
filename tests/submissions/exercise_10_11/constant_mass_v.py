"""Wrong on purpose: the kinetic energy uses M(0), the mass matrix at the equilibrium, as if it were constant: v's rate misses 1/2 Thetadot^T Mdot Thetadot."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
KP = np.array([40.0, 20.0])
KV = 10.0
M0 = arm.mass_matrix(np.zeros(2))


def control(t, q, qd, q_d, qd_d, qdd_d):
    return KP * (q_d - q) - arm.mass_matrix(q) @ (KV * qd) + arm.gravity(q)


def v(q, qd):
    return 0.5 * qd @ M0 @ qd + 0.5 * q @ (KP * q)


def vdot(q, qd):
    return -KV * (qd @ M0 @ qd)
