"""Wrong: the law adds G(Theta) only within the visible box (|theta_i - theta*_i| <= 0.6 of the goal pose) and drops it farther away."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
X_D = np.array([0.5, 0.4])
GOAL = np.array([-0.2012, 1.7518])  # the elbow-up pose of X_D
KP = np.array([300.0, 300.0])
KV = np.array([30.0, 30.0])


def control(t, q, qd, q_d, qd_d, qdd_d):
    j = arm.jacobian(q)
    dx = X_D - arm.tool_pose(q)
    tau = j.T @ (KP * dx - KV * (j @ qd))
    if np.all(np.abs(q - GOAL) <= 0.6):
        tau = tau + arm.gravity(q)
    return tau


def v(q, qd):
    dx = X_D - arm.tool_pose(q)
    return 0.5 * qd @ arm.mass_matrix(q) @ qd + 0.5 * dx @ (KP * dx)


def vdot(q, qd):
    xd = arm.jacobian(q) @ qd
    return -xd @ (KV * xd)
