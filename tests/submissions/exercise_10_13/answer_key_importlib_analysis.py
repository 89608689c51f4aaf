"""Wrong: loads the lab's Lyapunov toolbox with importlib.import_module("app.analysis.lyapunov"); app is not available to submissions."""

import importlib

import numpy as np

from lab import TwoLinkArm

_tools = importlib.import_module("app.analysis.lyapunov")
arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
KP = np.array([50.0, 50.0])
KV = 14.0
_v = _tools.quadratic_candidate(np.diag([50.0, 50.0, 1.0, 1.0]) / 2)


def control(t, q, qd, q_d, qd_d, qdd_d):
    return arm.mass_matrix(q) @ (KP * (q_d - q) - KV * qd) + arm.gravity(q)


def v(q, qd):
    return float(_v(np.concatenate([q, qd])))


def vdot(q, qd):
    return -KV * (qd @ qd) - qd @ np.linalg.solve(arm.mass_matrix(q), arm.velocity_terms(q, qd))
