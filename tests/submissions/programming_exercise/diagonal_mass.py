"""Wrong: alpha = diag(M(q)) only, so the joints stay coupled."""
import numpy as np

from lab import ThreeLinkArm

arm = ThreeLinkArm()
KP, KV = np.full(3, 100.0), np.full(3, 20.0)


def configure(payload_mass):
    global arm
    arm = ThreeLinkArm(payload_mass=payload_mass)
    return arm.params.payload_mass


def gains():
    return KP, KV


def control(t, q, qd, q_d, qd_d, qdd_d):
    tau_p = qdd_d + KV * (qd_d - qd) + KP * (q_d - q)
    return np.diag(arm.mass_matrix(q)) * tau_p + arm.velocity_terms(q, qd) + arm.gravity(q)
