"""Wrong: the servo law damps the measured velocity (-Kv qd) instead of the velocity error Kv (qd_d - qd), so moving targets lag."""

import numpy as np

from lab import ThreeLinkArm

arm = ThreeLinkArm()
KP = np.full(3, 100.0)
KV = 2.0 * np.sqrt(KP)


def configure(payload_mass):
    global arm
    arm = ThreeLinkArm(payload_mass=float(payload_mass))
    return arm.params.payload_mass


def gains():
    return KP, KV


def control(t, q, qd, q_d, qd_d, qdd_d):
    tau_p = qdd_d - KV * qd + KP * (q_d - q)
    return arm.mass_matrix(q) @ tau_p + arm.velocity_terms(q, qd) + arm.gravity(q) + arm.friction(q, qd)
