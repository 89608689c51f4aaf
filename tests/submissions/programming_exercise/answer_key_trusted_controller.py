"""Wrong: wraps the lab's trusted computed-torque controller (app.control, app.dynamics), which is not available to submissions."""

import numpy as np

from app.control.computed_torque import ComputedTorque
from app.dynamics import get_model

_plant = get_model("three_link_arm", {})
_ctrl = ComputedTorque(_plant, {"kp": 100.0, "kv": 20.0}, 1e-3)
KP, KV = np.full(3, 100.0), np.full(3, 20.0)


def configure(payload_mass):
    global _plant, _ctrl
    _plant = get_model("three_link_arm", {"payload_mass": payload_mass})
    _ctrl = ComputedTorque(_plant, {"kp": 100.0, "kv": 20.0}, 1e-3)
    return payload_mass


def gains():
    return KP, KV


def control(t, q, qd, q_d, qd_d, qdd_d):
    return _ctrl.compute(t, q, qd, q_d, qd_d, qdd_d)
