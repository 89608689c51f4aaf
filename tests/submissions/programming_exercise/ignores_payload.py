"""Subtly wrong: configure() ignores the payload, so the model is wrong whenever one is carried."""
import numpy as np

from lab import ThreeLinkArm

arm = ThreeLinkArm()
KP, KV = np.full(3, 100.0), np.full(3, 20.0)


def configure(payload_mass):
    return payload_mass


def gains():
    return KP, KV


def control(t, q, qd, q_d, qd_d, qdd_d):
    tau_p = qdd_d + KV * (qd_d - qd) + KP * (q_d - q)
    return arm.mass_matrix(q) @ tau_p + arm.velocity_terms(q, qd) + arm.gravity(q) + arm.friction(q, qd)
