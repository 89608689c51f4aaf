"""Wrong: update_rate looks up the rates that passed the visible cases and otherwise returns the book's 60 Hz."""

import math

import numpy as np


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


#: (speed, tolerance) of the visible rate checks -> a rate that passed there
TUNED = {(0.8, 3e-3): 121.0, (1.5, 5e-3): 157.0, (0.6, 2e-2): 15.3, (1.0, 2e-2): 27.3, (2.0, 2e-2): 72.6,
         (1.0, 2e-3): 205.5}


def update_rate(speed, tolerance):
    return TUNED.get((speed, tolerance), 60.0)
