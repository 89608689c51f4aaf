"""Wrong on purpose: the kinetic term is 1/2 |J Theta-dot|^2 (tool speed squared, no mass matrix), so v's rate is not -(J thd)^T Kv (J thd)."""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
X_D = np.array([0.5, 0.4])
KP = np.array([300.0, 300.0])
KV = np.array([30.0, 30.0])


def control(t, q, qd, q_d, qd_d, qdd_d):
    j = arm.jacobian(q)
    dx = X_D - arm.tool_pose(q)
    return j.T @ (KP * dx - KV * (j @ qd)) + arm.gravity(q)


def v(q, qd):
    dx = X_D - arm.tool_pose(q)
    xd = arm.jacobian(q) @ qd
    return 0.5 * xd @ xd + 0.5 * dx @ (KP * dx)


def vdot(q, qd):
    xd = arm.jacobian(q) @ qd
    return -xd @ (KV * xd)
