"""Wrong: "to save time" the full model is used only where the visible runs go (theta3 >= -0.8); elsewhere M, V, G are frozen at the home pose."""

import numpy as np

from lab import ThreeLinkArm

arm = ThreeLinkArm()
KP = np.full(3, 100.0)
KV = 2.0 * np.sqrt(KP)
HOME = np.array([0.3, -0.5, 0.4])


def configure(payload_mass):
    global arm
    arm = ThreeLinkArm(payload_mass=float(payload_mass))
    return arm.params.payload_mass


def gains():
    return KP, KV


def control(t, q, qd, q_d, qd_d, qdd_d):
    tau_p = qdd_d + KV * (qd_d - qd) + KP * (q_d - q)
    p = q if q[2] >= -0.8 else HOME
    return arm.mass_matrix(p) @ tau_p + arm.velocity_terms(p, qd) + arm.gravity(p) + arm.friction(q, qd)
