"""Wrong: S leaves out dV/dTheta (the change of the centrifugal and Coriolis terms with theta2)."""

import math

import numpy as np

OFFSET = np.array([0.3, -0.8])
AMPLITUDE = np.array([0.6, 0.5])
ARM = (2.0, 1.0, 0.5, 0.5, 9.8)
SERVO_RATE, KP = 500.0, 100.0


def mass_matrix(q, m1, m2, l1, l2):
    c2 = math.cos(q[1])
    m12 = l2**2 * m2 + l1 * l2 * m2 * c2
    return np.array([[l2**2 * m2 + 2 * l1 * l2 * m2 * c2 + l1**2 * (m1 + m2), m12], [m12, l2**2 * m2]])


def sensitivity(q, qd, accel, m1, m2, l1, l2, g):
    h = m2 * l1 * l2
    s1, s2, c2 = math.sin(q[0]), math.sin(q[1]), math.cos(q[1])
    s12 = math.sin(q[0] + q[1])
    dm2 = np.array([[-2 * h * s2, -h * s2], [-h * s2, 0.0]])
    g12 = -m2 * l2 * g * s12
    dg1 = np.array([g12 - (m1 + m2) * l1 * g * s1, g12])
    dg2 = np.array([g12, g12])
    return np.column_stack([dg1, dm2 @ accel + dg2])


def update_rate(speed, tolerance):
    f = speed / (4.0 * np.mean(np.abs(AMPLITUDE)))       # average |qd_d| of a sinusoid = 4 A f
    w = 2 * math.pi * f
    d = 0.0
    for t in np.linspace(0.0, 1.0 / f, 401):
        q = OFFSET + AMPLITUDE * math.sin(w * t)
        qd = AMPLITUDE * w * math.cos(w * t)
        qdd = -AMPLITUDE * w * w * math.sin(w * t)       # tau' on the path
        s = sensitivity(q, qd, qdd, *ARM)
        m = mass_matrix(q, *ARM[:4])
        d = max(d, float(np.max(np.abs(np.linalg.solve(m, s @ qd)))) / KP)
    rate = 1.0 / (1.0 / SERVO_RATE + 2.0 * tolerance / d)
    return min(SERVO_RATE, 1.5 * rate)
