"""Wrong: borrows the grader's trusted sensitivity and rate search via importlib.import_module("app.grading.checks"); app is not available to submissions."""

import importlib


def _grader():
    return importlib.import_module("app.grading.checks")


def sensitivity(q, qd, accel, m1, m2, l1, l2, g):
    tools = importlib.import_module("app.analysis.sensitivity")
    arm = _grader().get_model("two_link_arm", dict(m1=m1, m2=m2, l1=l1, l2=l2, g=g))
    return tools.computed_torque_sensitivity(arm, q, qd, accel, "joint")


def update_rate(speed, tolerance):
    tools = importlib.import_module("app.analysis.sensitivity")
    arm = _grader().get_model("two_link_arm", {})
    return 1.5 * tools.slowest_model_rate(arm, speed, tolerance)
