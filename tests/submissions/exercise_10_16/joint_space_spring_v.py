"""Wrong: v uses a joint-space spring 1/2 (Theta - Theta*)^T Kp (Theta - Theta*) although the law's spring acts on the tool position."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
X_D = np.array([0.5, 0.4])
GOAL = np.array([-0.20115044679716954, 1.7517827780414443])
KP = np.array([300.0, 300.0])
KV = np.array([30.0, 30.0])


def control(t, q, qd, q_d, qd_d, qdd_d):
    j = arm.jacobian(q)
    dx = X_D - arm.tool_pose(q)
    return j.T @ (KP * dx - KV * (j @ qd)) + arm.gravity(q)


def v(q, qd):
    e = q - GOAL
    return 0.5 * qd @ arm.mass_matrix(q) @ qd + 0.5 * e @ (KP * e)


def vdot(q, qd):
    xd = arm.jacobian(q) @ qd
    return -xd @ (KV * xd)
