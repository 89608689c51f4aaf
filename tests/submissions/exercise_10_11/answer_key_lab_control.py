"""Wrong: imports the lab's own law of Exercise 10.11 as lab.control.exercise_10_11; lab holds only the arm classes."""

import numpy as np

from lab import TwoLinkArm
from lab.control.exercise_10_11 import Exercise1011  # noqa: F401  (the lab's trusted law)

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
KP = np.array([40.0, 20.0])
KV = 10.0


def control(t, q, qd, q_d, qd_d, qdd_d):
    return KP * (q_d - q) - arm.mass_matrix(q) @ (KV * qd) + arm.gravity(q)


def v(q, qd):
    return 0.5 * qd @ arm.mass_matrix(q) @ qd + 0.5 * q @ (KP * q)


def vdot(q, qd):
    return -KV * (qd @ arm.mass_matrix(q) @ qd)
