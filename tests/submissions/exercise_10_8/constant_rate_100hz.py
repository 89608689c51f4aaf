"""Wrong: a constant 100 Hz model rate, whatever the speed and the tolerance.

Configuration-space form (Fig. 10.7): tau = M(Theta) tau' + B(Theta)[thd1 thd2] + C(Theta)[thd^2] + G(Theta).
For the two-link arm only theta2 enters M, B, C (h = m2 l1 l2):
  dM/dtheta2 = [[-2 h s2, -h s2], [-h s2, 0]],  dM/dtheta1 = 0,
  V = (-h s2 thd2^2 - 2 h s2 thd1 thd2, h s2 thd1^2)  ->  dV/dtheta2 = h c2 (-thd2^2 - 2 thd1 thd2, thd1^2),
  G = (m2 l2 g c12 + (m1 + m2) l1 g c1, m2 l2 g c12)  ->  dG/dtheta1 = (-m2 l2 g s12 - (m1 + m2) l1 g s1, -m2 l2 g s12),
                                                          dG/dtheta2 = (-m2 l2 g s12, -m2 l2 g s12).
S[:, k] = dM/dtheta_k tau' + dV/dtheta_k + dG/dtheta_k.

Update rate: between model updates Theta drifts by about Thetadot * age, so the held torque is off by
S Thetadot age, a sawtooth of slope S Thetadot. Under computed torque a torque error acts like a
disturbance (eq. 10.20), E = Kp^-1 M^-1 delta_tau at low frequency (eq. 10.21), and the loop averages
the sawtooth to its mean, half its peak. With updates every T: |delta E| ~ D T / 2,
D = max over the path, joints of |M^-1 S Thetadot|_j / kp_j, so rate >= D / (2 tol) (plus one servo
tick of age). S grows with speed itself (tau' and V are quadratic in it), so the rate grows faster than
linearly with the average joint speed, and inversely with the tolerance. A safety factor of 1.5 covers
the loop's dynamics, which the rule ignores.
"""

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
    dv2 = h * c2 * np.array([-qd[1] ** 2 - 2 * qd[0] * qd[1], qd[0] ** 2])
    g12 = -m2 * l2 * g * s12
    dg1 = np.array([g12 - (m1 + m2) * l1 * g * s1, g12])
    dg2 = np.array([g12, g12])
    return np.column_stack([dg1, dm2 @ accel + dv2 + dg2])


def update_rate(speed, tolerance):
    return 100.0

def _unused(speed, tolerance):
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
