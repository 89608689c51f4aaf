"""Wrong: jacobian() returns J^T (rows and columns swapped), and alpha and beta are built from it."""

import math

import numpy as np


def kinematics(q, l1, l2):
    return np.array([l1 * math.cos(q[0]) + l2 * math.cos(q[0] + q[1]),
                     l1 * math.sin(q[0]) + l2 * math.sin(q[0] + q[1])])


def jacobian(q, l1, l2):
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    # row i = d chi / d theta_i (the slip: that is a column of J)
    return np.array([[-l1 * s1 - l2 * s12, l1 * c1 + l2 * c12], [-l2 * s12, l2 * c12]])


def _joint_terms(q, qd, m1, m2, l1, l2, g):
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    m12 = l2**2 * m2 + l1 * l2 * m2 * c2
    m = np.array([[l2**2 * m2 + 2 * l1 * l2 * m2 * c2 + l1**2 * (m1 + m2), m12], [m12, l2**2 * m2]])
    h = m2 * l1 * l2 * s2
    v = np.array([-h * qd[1] ** 2 - 2 * h * qd[0] * qd[1], h * qd[0] ** 2])
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    gr = np.array([m2 * l2 * g * c12 + (m1 + m2) * l1 * g * c1, m2 * l2 * g * c12])
    return m, v, gr


def _jdot_qd(q, qd, l1, l2):
    w1, w12 = qd[0], qd[0] + qd[1]
    return -(l1 * w1**2 * np.array([math.cos(q[0]), math.sin(q[0])])
             + l2 * w12**2 * np.array([math.cos(q[0] + q[1]), math.sin(q[0] + q[1])]))


def alpha(q, qd, m1, m2, l1, l2, g):
    m, _, _ = _joint_terms(q, qd, m1, m2, l1, l2, g)
    ji = np.linalg.inv(jacobian(q, l1, l2))
    return ji.T @ m @ ji


def beta(q, qd, m1, m2, l1, l2, g):
    m, v, gr = _joint_terms(q, qd, m1, m2, l1, l2, g)
    ji = np.linalg.inv(jacobian(q, l1, l2))
    return ji.T @ (v - m @ ji @ _jdot_qd(q, qd, l1, l2)) + ji.T @ gr


def gains():
    return np.full(2, 100.0), np.full(2, 20.0)
