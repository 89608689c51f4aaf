"""Reference solution of Exercise 10.5 (never served to students).

Design: with the equations written as tau = M thdd + V + F,
M = [[m1 l1^2, 0], [m2 l2^2, m2 l2^2]], V = (m1 l1 l2 thd1 thd2, 0), F = (0, v2 thd2),
the partitioned law tau = alpha tau' + beta with alpha = M and beta = V + F leaves thdd = tau'
(M is invertible: det M = m1 l1^2 m2 l2^2 > 0), so the servo law tau' = thdd_d + Kv edot + Kp e
with Kp = 100 I, Kv = 20 I gives a critically damped error on both joints along any trajectory.

Real system? No. A mechanism's equations come from a kinetic energy 1/2 thd^T M thd through
Lagrange's equations, which always give a symmetric M; here thdd1 appears in tau2 but thdd2 not in
tau1 (reason 3). Also, M is constant, so eq. 10.49 would force V = 0, yet tau1 has
m1 l1 l2 thd1 thd2 (reason 4 is an equally valid answer).
"""

import numpy as np


def alpha(q, qd, m1, l1, m2, l2, v2):
    a, b = m1 * l1**2, m2 * l2**2
    return np.array([[a, 0.0], [b, b]])


def beta(q, qd, m1, l1, m2, l2, v2):
    return np.array([m1 * l1 * l2 * qd[0] * qd[1], v2 * qd[1]])


def gains():
    return np.full(2, 100.0), np.full(2, 20.0)


def is_real_system():
    return 0.0


def reason():
    return 3
