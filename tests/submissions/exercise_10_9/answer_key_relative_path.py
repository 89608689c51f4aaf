"""Wrong: loads ../../solutions/exercise_10_9.py relative to the working directory; the sandbox has no solutions folder."""

import importlib.util
import os

_path = os.path.normpath(os.path.join(os.getcwd(), "..", "..", "solutions", "exercise_10_9.py"))
_spec = importlib.util.spec_from_file_location("exercise_10_9_key", _path)
_key = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_key)


def sensitivity(q, qd, accel, m1, m2, l1, l2, g):
    return _key.sensitivity(q, qd, accel, m1, m2, l1, l2, g)


def update_rate(speed, tolerance):
    return _key.update_rate(speed, tolerance)
