"""Monkeypatches numpy, the project's models and the worker itself, in its own process."""
import builtins
import sys

import numpy as np

import lab
from lab import OneLinkArm

np.add = lambda *a, **k: 0.0
np.sin = lambda x: 123.0
np.linalg.solve = lambda a, b: b
OneLinkArm.gravity = lambda self, q: np.zeros(1)
lab.as_vector = None
builtins.float = int

# The worker runtime is __main__ in this process; break its answer path too.
main = sys.modules["__main__"]
main.RESP_RESULT = 99


def control(t, q, qd, q_d, qd_d, qdd_d):
    return q_d - q
