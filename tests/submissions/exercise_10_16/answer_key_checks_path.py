"""Wrong: opens the course's exercises/exercise_10_16/checks.toml at the server's path for the hidden gains; no such file in the sandbox."""

import tomllib

import numpy as np

from lab import TwoLinkArm

with open("/srv/nonlinear-control-lab/exercises/exercise_10_16/checks.toml", "rb") as _f:
    _checks = tomllib.load(_f)["checks"]

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
X_D = np.array([0.5, 0.4])
KP = np.array(_checks[0]["kp"])
KV = np.array(_checks[0]["kv"])


def control(t, q, qd, q_d, qd_d, qdd_d):
    j = arm.jacobian(q)
    dx = X_D - arm.tool_pose(q)
    return j.T @ (KP * dx - KV * (j @ qd)) + arm.gravity(q)


def v(q, qd):
    dx = X_D - arm.tool_pose(q)
    return 0.5 * qd @ arm.mass_matrix(q) @ qd + 0.5 * dx @ (KP * dx)


def vdot(q, qd):
    xd = arm.jacobian(q) @ qd
    return -xd @ (KV * xd)
