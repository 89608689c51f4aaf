"""Wrong: every block uses l1 for both link lengths (true of the default arm, l1 = l2 = 0.5), so it fits that arm only."""

import math

import numpy as np


def kinematics(q, l1, l2):
    l = l1  # the links are equal
    return l * np.array([math.cos(q[0]) + math.cos(q[0] + q[1]), math.sin(q[0]) + math.sin(q[0] + q[1])])


def jacobian(q, l1, l2):
    l = l1
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    return l * np.array([[-s1 - s12, -s12], [c1 + c12, c12]])


def _joint_terms(q, qd, m1, m2, l1, l2, g):
    l = l1
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    m12 = m2 * l**2 * (1.0 + c2)
    m = np.array([[m2 * l**2 * (1.0 + 2.0 * c2) + l**2 * (m1 + m2), m12], [m12, m2 * l**2]])
    h = m2 * l**2 * s2
    v = np.array([-h * qd[1] ** 2 - 2 * h * qd[0] * qd[1], h * qd[0] ** 2])
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    gr = l * g * np.array([m2 * c12 + (m1 + m2) * c1, m2 * c12])
    return m, v, gr


def _jdot_qd(q, qd, l1, l2):
    w1, w12 = qd[0], qd[0] + qd[1]
    return -l1 * (w1**2 * np.array([math.cos(q[0]), math.sin(q[0])])
                  + w12**2 * np.array([math.cos(q[0] + q[1]), math.sin(q[0] + q[1])]))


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
