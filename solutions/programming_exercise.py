"""Reference solution of the programming exercise, Part 10 (never served to students).

Computed torque (Fig. 10.5): tau = M(q) tau' + V(q, qd) + G(q) + F(q, qd) (eqs. 10.13-10.14),
tau' = qdd_d + Kv edot + Kp e (eq. 10.15). The model makes every joint a unit mass, so the
error equation edd + Kv edot + Kp e = 0 (eq. 10.17) is decoupled and configuration-independent:
kv = 2 sqrt(kp) = 20 is critically damped everywhere (eq. 10.18).
"""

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
    tau_p = qdd_d + KV * (qd_d - qd) + KP * (q_d - q)
    return arm.mass_matrix(q) @ tau_p + arm.velocity_terms(q, qd) + arm.gravity(q) + arm.friction(q, qd)
