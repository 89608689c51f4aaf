"""Reference solution of Exercise 10.11 (never served to students).

Proof sketch. With tau = -Kp Theta - M Kv Thetadot + G the closed loop is
M Thetaddot + V = -Kp Theta - kv M Thetadot. Take v = 1/2 Thetadot^T M Thetadot + 1/2 Theta^T Kp Theta
(eq. 10.47 with E = -Theta): positive definite because M and Kp are. Using eq. 10.49,
vdot = Thetadot^T (M Thetaddot + 1/2 Mdot Thetadot) + Theta^T Kp Thetadot = -kv Thetadot^T M Thetadot <= 0.
vdot = 0 only where Thetadot = 0; staying there needs Thetaddot = 0, hence Kp Theta = 0, Theta = 0
(LaSalle, as in eqs. 10.50-10.51): globally asymptotically stable.
"""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
KP = np.array([40.0, 20.0])
KV = 10.0


def control(t, q, qd, q_d, qd_d, qdd_d):
    e = q_d - q
    return KP * e - arm.mass_matrix(q) @ (KV * qd) + arm.gravity(q)


def v(q, qd):
    return 0.5 * qd @ arm.mass_matrix(q) @ qd + 0.5 * q @ (KP * q)


def vdot(q, qd):
    return -KV * (qd @ arm.mass_matrix(q) @ qd)
