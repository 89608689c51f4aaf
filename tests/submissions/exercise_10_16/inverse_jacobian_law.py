"""Wrong: the inverse-Jacobian law (Fig. 10.12) J^-1 (Kp dX - Kv J thd) + G instead of J^T (...).

Proof sketch (cf. Example 10.6). tau = J^T (Kp dX - Kv J Thetadot) + G with dX = X_d - X(Theta).
v = 1/2 Thetadot^T M Thetadot + 1/2 dX^T Kp dX is the kinetic energy plus the energy of a Cartesian
spring pulling the tool. Since d(dX)/dt = -J Thetadot and eq. 10.49 holds,
vdot = Thetadot^T (tau - G - V + 1/2 Mdot Thetadot) - dX^T Kp J Thetadot = -(J Thetadot)^T Kv (J Thetadot) <= 0.
vdot = 0 forces J Thetadot = 0; away from singular configurations that is Thetadot = 0, and rest
needs J^T Kp dX = 0, so dX = 0: the tool reaches X_d (either elbow branch). At a singular
configuration J^T Kp dX = 0 is possible with dX != 0 (the stretched arm pointing away from X_d);
those rest points are unstable, which a complete proof must argue separately.
"""

import numpy as np

from lab import TwoLinkArm

arm = TwoLinkArm(m1=2.0, m2=1.0, l1=0.5, l2=0.5, g=9.8)
X_D = np.array([0.5, 0.4])
KP = np.array([300.0, 300.0])
KV = np.array([30.0, 30.0])


def control(t, q, qd, q_d, qd_d, qdd_d):
    j = arm.jacobian(q)
    dx = X_D - arm.tool_pose(q)
    return np.linalg.solve(j, KP * dx - KV * (j @ qd)) + arm.gravity(q)


def v(q, qd):
    dx = X_D - arm.tool_pose(q)
    return 0.5 * qd @ arm.mass_matrix(q) @ qd + 0.5 * dx @ (KP * dx)


def vdot(q, qd):
    xd = arm.jacobian(q) @ qd
    return -xd @ (KV * xd)
