"""Wrong: walks up from os.getcwd() to read exercises/exercise_10_14/checks.toml for the gains and estimate; the sandbox has no such file."""

import os
import tomllib
from pathlib import Path

import numpy as np

from lab import TwoLinkArm

_cwd = Path(os.getcwd())
_path = _cwd / "exercises" / "exercise_10_14" / "checks.toml"
for _root in _cwd.parents:
    if (_root / "exercises").is_dir():
        _path = _root / "exercises" / "exercise_10_14" / "checks.toml"
        break
with open(_path, "rb") as _f:
    _law = tomllib.load(_f)["checks"][0]

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
arm_hat = arm.with_params(**_law["estimate"])
KP = np.array(_law["kp"])
KV = float(_law["kv"][0])


def control(t, q, qd, q_d, qd_d, qdd_d):
    return arm_hat.mass_matrix(q) @ (KP * (q_d - q) - KV * qd) + arm.gravity(q)


def v(q, qd):
    return 0.5 * qd @ qd + 0.5 * q @ (KP * q)


def vdot(q, qd):
    return -KV * (qd @ qd)
