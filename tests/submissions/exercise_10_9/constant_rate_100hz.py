"""Wrong: a constant 100 Hz model rate, whatever the speed and the tolerance.

Cartesian configuration-space form (Example 6.6, Fig. 10.15): F = Mx(Theta) F' + Bx(Theta)[thd1 thd2]
+ Cx(Theta)[thd^2] + Gx(Theta), tau = J^T(Theta) F. With Mx = J^-T M J^-1, Vx = J^-T (V - M J^-1 Jdot thd),
Gx = J^-T G the computed torque is

    tau = M u + V + G,   u = J^-1 (F' - Jdot thd)     (the joint acceleration the law asks for)

and, with F' and thd held (d J^-1 = -J^-1 dJ J^-1),

    S[:, k] = dM/dtheta_k u - M J^-1 (dJ/dtheta_k u + d(Jdot thd)/dtheta_k) + dV/dtheta_k + dG/dtheta_k.

The J^-1 factors make S grow like 1 / sin(theta2) near the singular configurations: the Cartesian
model must be recomputed ever more often as the arm approaches them.

Update rate: as in Exercise 10.8, the held model is off by S thd age; the decoupled Cartesian loop
turns a torque error delta_tau into a tool acceleration J M^-1 delta_tau, so the extra Cartesian
error is about D T / 2 with D = max over the path of |J M^-1 S thd|_i / kp, and rate ~ D / (2 tol)
(plus one tick). The dual-rate law of Fig. 10.15 keeps J (hence J^T) at the servo rate, which the
estimate does not credit, and the loop's dynamics add to the error; a safety factor of 2 covers both.
"""

import math

import numpy as np

OFFSET = np.array([0.4, -1.4])
AMPLITUDE = np.array([0.5, 0.5])
ARM = (2.0, 1.0, 0.5, 0.5, 9.8)
SERVO_RATE, KP = 500.0, 100.0


def _terms(q, qd, m1, m2, l1, l2, g):
    s1, c1, s2, c2 = math.sin(q[0]), math.cos(q[0]), math.sin(q[1]), math.cos(q[1])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    h = m2 * l1 * l2
    m12 = l2**2 * m2 + h * c2
    m = np.array([[l2**2 * m2 + 2 * h * c2 + l1**2 * (m1 + m2), m12], [m12, l2**2 * m2]])
    j = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
    w1, w12 = qd[0], qd[0] + qd[1]
    jdq = -(l1 * w1**2 * np.array([c1, s1]) + l2 * w12**2 * np.array([c12, s12]))
    # partial derivatives, index k = d/dtheta_k
    dm = [np.zeros((2, 2)), np.array([[-2 * h * s2, -h * s2], [-h * s2, 0.0]])]
    dv = [np.zeros(2), h * c2 * np.array([-qd[1] ** 2 - 2 * qd[0] * qd[1], qd[0] ** 2])]
    g12 = -m2 * l2 * g * s12
    dg = [np.array([g12 - (m1 + m2) * l1 * g * s1, g12]), np.array([g12, g12])]
    dj12 = np.array([[-l2 * c12, -l2 * c12], [-l2 * s12, -l2 * s12]])
    dj = [np.array([[-l1 * c1 - l2 * c12, -l2 * c12], [-l1 * s1 - l2 * s12, -l2 * s12]]), dj12]
    d12 = -l2 * w12**2 * np.array([-s12, c12])
    djq = [-l1 * w1**2 * np.array([-s1, c1]) + d12, d12]
    return m, j, jdq, dm, dv, dg, dj, djq


def sensitivity(q, qd, accel, m1, m2, l1, l2, g):
    m, j, jdq, dm, dv, dg, dj, djq = _terms(q, qd, m1, m2, l1, l2, g)
    u = np.linalg.solve(j, accel - jdq)
    cols = [dm[k] @ u - m @ np.linalg.solve(j, dj[k] @ u + djq[k]) + dv[k] + dg[k] for k in range(2)]
    return np.column_stack(cols)


def update_rate(speed, tolerance):
    return 100.0

def _unused(speed, tolerance):
    f = speed / (4.0 * np.mean(np.abs(AMPLITUDE)))
    w = 2 * math.pi * f
    d = 0.0
    for t in np.linspace(0.0, 1.0 / f, 401):
        q = OFFSET + AMPLITUDE * math.sin(w * t)
        qd = AMPLITUDE * w * math.cos(w * t)
        qdd = -AMPLITUDE * w * w * math.sin(w * t)
        m, j, jdq, *_ = _terms(q, qd, *ARM)
        accel = j @ qdd + jdq                      # F' on the path: the tool's acceleration
        s = sensitivity(q, qd, accel, *ARM)
        d = max(d, float(np.max(np.abs(j @ np.linalg.solve(m, s @ qd)))) / KP)
    rate = 1.0 / (1.0 / SERVO_RATE + 2.0 * tolerance / d)
    return min(SERVO_RATE, 2.0 * rate)
