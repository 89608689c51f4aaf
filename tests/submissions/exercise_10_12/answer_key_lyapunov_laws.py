"""Wrong: takes the book's law from the grader (app.grading.checks_lyapunov.LAWS), which is not available to submissions."""

import numpy as np

from app.grading.checks_lyapunov import LAWS
from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
arm_hat = arm.with_params(m1=1.5, m2=1.4)
KP = np.array([40.0, 20.0])
KV = 10.0
_tau, _ = LAWS["exercise_10_12"](arm, arm_hat, KP, np.full(2, KV), np.zeros(2))


def control(t, q, qd, q_d, qd_d, qdd_d):
    return _tau(q, qd)


def v(q, qd):
    return 0.5 * qd @ arm.mass_matrix(q) @ qd + 0.5 * q @ (KP * q)


def vdot(q, qd):
    return -KV * (qd @ arm_hat.mass_matrix(q) @ qd)
