"""Reference solution of Exercise 10.13 (never served to students).

Proof sketch. With tau = -M [Kp Theta + Kv Thetadot] + G the closed loop is
Thetaddot + kv Thetadot + Kp Theta = -M^-1 V(Theta, Thetadot): the gains act on a unit mass but
the velocity terms are not cancelled. Take v = 1/2 Thetadot^T Thetadot + 1/2 Theta^T Kp Theta. Then
vdot = -kv |Thetadot|^2 - Thetadot^T M^-1 V. V is quadratic in Thetadot, |M^-1 V| <= c |Thetadot|^2
(c ~ 1.9 1/rad for this arm), so vdot <= -|Thetadot|^2 (kv - c |Thetadot|) <= 0 wherever
|Thetadot| < kv / c (~7 rad/s here). LaSalle: vdot = 0 only at Thetadot = 0, where the loop gives
Thetaddot = -Kp Theta, so the arm can rest only at Theta = 0. Stability is asymptotic but LOCAL:
the region of attraction contains every level set {v < 1/2 (kv / c)^2}.
"""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
KP = np.array([50.0, 50.0])
KV = 14.0


def control(t, q, qd, q_d, qd_d, qdd_d):
    return arm.mass_matrix(q) @ (KP * (q_d - q) - KV * qd) + arm.gravity(q)


def v(q, qd):
    return 0.5 * qd @ qd + 0.5 * q @ (KP * q)


def vdot(q, qd):
    return -KV * (qd @ qd) - qd @ np.linalg.solve(arm.mass_matrix(q), arm.velocity_terms(q, qd))
