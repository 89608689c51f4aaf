"""All compiled code of the fast path: plant terms, control laws and the sampled-data loop.

It lives in one file on purpose: numba's disk cache (``cache=True``) checks
only the source file that defines a function, so a loop cached in one file
would keep stale copies of kernels edited in another. Here any edit
invalidates everything together.

Plant kernels
-------------
``terms(code, p, q, qd, M, V, G, S)`` fills M(q, qd), V(q, qd), G(q) and the
smooth friction S(q, qd) of eq. 10.12 for model ``code`` from the flat
parameter array ``p`` (see :mod:`app.sim.fast.models` for the codes and the
packing); it returns 1 if (q, qd) is outside the domain where M is defined
(the ``check_domain`` of Exercise 10.1). The Coulomb levels are an array.
Each branch mirrors its class's methods line by line (same operation order).

Control kernels
---------------
``control(code, ...)`` evaluates one servo tick of a built-in law (codes in
:mod:`app.sim.fast.controllers`), writing the torque and the signals
``tau_servo``, ``tau_model`` and a third (``integral`` for PID,
``model_age`` for dual rate).

The loop
--------
``run_loop`` is :func:`app.sim.simulator.simulate` statement for statement
(ZOH torque, RK4 substeps, Karnopp stick-slip with velocity resets, delay,
disturbance and noise samples, divergence check). Model and law are chosen
by integer codes inside the loop -- a predictable branch -- so every pair
shares one type signature and one compilation. Status codes in ``info[0]``:
0 ok, 1 controller domain error, 2 controller returned a non-finite torque,
3 plant domain error at a tick's record, 4 plant domain error while
integrating over a tick, 5 diverged; ``info[1]`` is the last recorded tick
and ``errstate`` rows hold (q, qd, tau + tau_d) of the failing evaluation
(the torque for status 2, the state for status 5).

Nothing here allocates on the hot path: callers own the scratch arrays.
The kernels the loop calls each tick are compiled without numba's reference
counting (``_nrt=False``; they allocate nothing, so they need none) and are
ordinary calls rather than ``inline="always"``: numba increfs and decrefs
every array argument of a function it compiles with reference counting, and
those atomic operations took half of the loop's time (measured with perf).
For the same reason the loop passes 1-D scratch rows instead of views
(``qdes[k]``, ``K[0]``) and Karnopp's work arrays are allocated once.
Departures from the NumPy reference are in the small solves and
matrix-vector products (LDL^T / elimination here, LAPACK/BLAS there), a few
ulps per evaluation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["terms", "solve_mass", "karnopp", "acceleration", "control", "run_loop", "RUNNERS", "sign",
           "ERR_DOMAIN", "ERR_SINGULAR"]

#: Error codes returned by the plant kernels.
ERR_DOMAIN = 1      # outside the model's domain (DomainError)
ERR_SINGULAR = 2    # M singular / not positive definite (SingularMassMatrix)

# Indices into a control law's flag array ``fl`` (filled by controllers.pack_controller).
F_USE_QDD, F_HAS_ILIM, F_HAS_TLIM, F_USE_V, F_FULL_M, F_USE_F, F_DT, F_RATIO = range(8)


# -- plant terms --------------------------------------------------------------------
@njit(cache=True, inline="always")
def sign(x: float) -> float:
    """np.sign for a float (0 at 0, NaN for NaN)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x  # 0.0, -0.0 or NaN, as np.sign


@njit(cache=True, error_model="numpy", _nrt=False)
def terms(code, p, q, qd, M, V, G, S):
    """Fill M, V, G, S of eq. 10.12 for model ``code``; 1 if outside the domain of M, else 0.

    Operation order follows each class's methods line by line.
    """
    if code == 2:  # three-link arm (ThreeLinkArm, Part 10)
        s, inertia, mu, l1, l2, m1, g = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
        c2, c3, c23 = math.cos(q[1]), math.cos(q[2]), math.cos(q[1] + q[2])
        m33 = inertia
        m23 = inertia + s * l2 * c3
        m13 = m23 + s * l1 * c23
        m22 = inertia + mu * l2**2 + 2.0 * s * l2 * c3
        m12 = m22 + mu * l1 * l2 * c2 + s * l1 * c23
        m11 = m22 + (m1 + mu) * l1**2 + 2.0 * mu * l1 * l2 * c2 + 2.0 * s * l1 * c23
        M[0, 0] = m11; M[0, 1] = m12; M[0, 2] = m13
        M[1, 0] = m12; M[1, 1] = m22; M[1, 2] = m23
        M[2, 0] = m13; M[2, 1] = m23; M[2, 2] = m33
        s2, s3, s23 = math.sin(q[1]), math.sin(q[2]), math.sin(q[1] + q[2])
        h2 = l1 * (mu * l2 * s2 + s * s23)
        h3 = s * (l1 * s23 + l2 * s3)
        k3 = s * l2 * s3
        d1, d2, d3 = qd[0], qd[1], qd[2]
        w3 = d3 * (2.0 * d1 + 2.0 * d2 + d3)
        V[0] = -h2 * d2 * (2.0 * d1 + d2) - h3 * w3
        V[1] = h2 * d1**2 - k3 * w3
        V[2] = s * l1 * s23 * d1**2 + k3 * (d1 + d2) ** 2
        g3 = g * s * math.cos(q[0] + q[1] + q[2])
        g2 = g * mu * l2 * math.cos(q[0] + q[1]) + g3
        G[0] = g2 + g * (m1 + mu) * l1 * math.cos(q[0])
        G[1] = g2
        G[2] = g3
        S[0] = p[7] * qd[0]; S[1] = p[8] * qd[1]; S[2] = p[9] * qd[2]
        return 0
    if code == 1:  # two-link arm (Sec. 6.7)
        h, a22, a11, m2, l1, l2, g, m1 = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
        hc = h * math.cos(q[1])
        m12 = a22 + hc
        M[0, 0] = a22 + 2.0 * hc + a11; M[0, 1] = m12
        M[1, 0] = m12; M[1, 1] = a22
        hs = h * math.sin(q[1])
        V[0] = -hs * qd[1] * (qd[1] + 2.0 * qd[0])
        V[1] = hs * qd[0] ** 2
        g2 = m2 * l2 * g * math.cos(q[0] + q[1])
        G[0] = g2 + (m1 + m2) * l1 * g * math.cos(q[0])
        G[1] = g2
        S[0] = p[8] * qd[0]; S[1] = p[9] * qd[1]
        return 0
    if code == 0:  # one-link arm (Example 10.3, eq. 10.6)
        m, l, g = p[0], p[1], p[2]
        M[0, 0] = m * l**2
        V[0] = 0.0
        G[0] = m * l * g * math.cos(q[0])
        S[0] = p[3] * qd[0]
        return 0
    if code == 3:  # mass-spring block (Fig. 9.6, eqs. 10.1, 10.4)
        x = q[0]
        M[0, 0] = p[0]
        V[0] = 0.0
        G[0] = p[2] * x + p[3] * x**3.0  # pow, as NumPy's x**3
        S[0] = p[1] * qd[0]
        return 0
    if code == 4:  # two-mass system (Exercise 10.7)
        M[0, 0] = p[0]; M[0, 1] = 0.0; M[1, 0] = 0.0; M[1, 1] = p[1]
        V[0] = 0.0; V[1] = 0.0
        G[0] = p[2] * q[0] + p[3] * q[1]
        G[1] = p[4] * q[0] + p[5] * q[1]
        S[0] = p[6] * qd[0] + p[7] * qd[1]
        S[1] = p[8] * qd[0] + p[9] * qd[1]
        return 0
    if code == 5:  # Exercise 10.1
        bad = 0
        if q[0] < 0:
            bad = 1
            M[0, 0] = math.nan
        else:
            M[0, 0] = p[0] * math.sqrt(q[0]) + p[1]
        V[0] = p[2] * qd[0] ** 2
        G[0] = -p[3] * math.sin(q[0])
        S[0] = 0.0
        return bad
    if code == 6:  # Exercise 10.2
        M[0, 0] = p[0]
        V[0] = p[1] * q[0] * qd[0] + p[2] * qd[0] ** 3.0
        G[0] = p[3]
        S[0] = 0.0
        return 0
    if code == 7:  # Exercise 10.5 (non-symmetric "mass matrix")
        a, b = p[0], p[1]
        M[0, 0] = a; M[0, 1] = 0.0; M[1, 0] = b; M[1, 1] = b
        V[0] = p[2] * qd[0] * qd[1]; V[1] = 0.0
        G[0] = 0.0; G[1] = 0.0
        S[0] = 0.0; S[1] = p[3] * qd[1]
        return 0
    if code == 8:  # Exercise 10.10
        M[0, 0] = p[0]
        V[0] = p[1] * q[0] * qd[0]
        G[0] = p[2]
        S[0] = 0.0
        return 0
    if code == 9:  # Exercise 10.17 (inertia a x^2 xd)
        x, xd = q[0], qd[0]
        M[0, 0] = p[0] * x**2 * xd
        V[0] = p[1] * qd[0] ** 2
        G[0] = p[2] * math.sin(q[0])
        S[0] = 0.0
        return 0
    if code == 11:  # a serial chain of modified DH links (SerialChain, Puma560): Newton-Euler
        _chain_terms(p, q, qd, M, V, G, S)
        return 0
    # code 10: Exercise 10.18
    M[0, 0] = p[0]
    V[0] = p[1] * qd[0] ** 2
    G[0] = 0.0
    S[0] = p[2] * qd[0]
    return 0


# -- the general serial chain (code 11) ------------------------------------------------
# Packing (app.sim.fast.models.pack_model): p[0] = n, p[1:4] = gravity, then CHAIN_LINK values per link
# (revolute, a, cos alpha, sin alpha, d, theta offset, mass, com[3], inertia[9] row-major, viscous), then
# scratch the kernels write (the rotations, origins and the Newton-Euler iterates of one call), so that
# nothing is allocated per evaluation.
CHAIN_HEAD = 4
CHAIN_LINK = 20


@njit(cache=True, error_model="numpy", _nrt=False, fastmath={"contract"})
def _chain_geometry(p, q, n, sR, sP):
    """^{i-1}_i R (row-major, 9 values) and ^{i-1}P_i of eq. 3.6 for i = 1..n, into p's scratch."""
    for k in range(n):
        b = CHAIN_HEAD + CHAIN_LINK * k
        if p[b] > 0.5:
            theta, d = q[k] + p[b + 5], p[b + 4]
        else:
            theta, d = p[b + 5], q[k] + p[b + 4]
        ct, st, ca, sa = math.cos(theta), math.sin(theta), p[b + 2], p[b + 3]
        r = sR + 9 * k
        p[r] = ct; p[r + 1] = -st; p[r + 2] = 0.0
        p[r + 3] = st * ca; p[r + 4] = ct * ca; p[r + 5] = -sa
        p[r + 6] = st * sa; p[r + 7] = ct * sa; p[r + 8] = ca
        o = sP + 3 * k
        p[o] = p[b + 1]; p[o + 1] = -sa * d; p[o + 2] = ca * d


@njit(cache=True, error_model="numpy", _nrt=False, fastmath={"contract"})
def _rotate(p, r, x, y, z):
    """R (x, y, z) for the row-major rotation at p[r:r + 9]."""
    return (p[r] * x + p[r + 1] * y + p[r + 2] * z, p[r + 3] * x + p[r + 4] * y + p[r + 5] * z,
            p[r + 6] * x + p[r + 7] * y + p[r + 8] * z)


@njit(cache=True, error_model="numpy", _nrt=False, fastmath={"contract"})
def _chain_inward(p, n, sR, sP, sF, sT):
    """The inward iterations, i = n .. 1 (eqs. 6.51-6.53), from the links' F, N at p[sF + 6 (i - 1)]; beyond
    link n, f = n = 0. The joint forces go to p[sT:sT + n]."""
    fx = fy = fz = 0.0
    mx = my = mz = 0.0
    r = -1
    ox = oy = oz = 0.0
    for i in range(n, 0, -1):
        if r < 0:   # R_next = identity
            rfx, rfy, rfz = fx, fy, fz
            rnx, rny, rnz = mx, my, mz
        else:
            rfx, rfy, rfz = _rotate(p, r, fx, fy, fz)
            rnx, rny, rnz = _rotate(p, r, mx, my, mz)
        f = sF + 6 * (i - 1)
        b = CHAIN_HEAD + CHAIN_LINK * (i - 1)
        Fx, Fy, Fz = p[f], p[f + 1], p[f + 2]
        px, py, pz = p[b + 7], p[b + 8], p[b + 9]
        nfx = rfx + Fx; nfy = rfy + Fy; nfz = rfz + Fz                     # eq. 6.51
        nmx = p[f + 3] + rnx + (py * Fz - pz * Fy) + (oy * rfz - oz * rfy)  # eq. 6.52
        nmy = p[f + 4] + rny + (pz * Fx - px * Fz) + (oz * rfx - ox * rfz)
        nmz = p[f + 5] + rnz + (px * Fy - py * Fx) + (ox * rfy - oy * rfx)
        p[sT + i - 1] = nmz if p[b] > 0.5 else nfz                           # eq. 6.53
        fx, fy, fz, mx, my, mz = nfx, nfy, nfz, nmx, nmy, nmz
        r = sR + 9 * (i - 1)
        o = sP + 3 * (i - 1)
        ox, oy, oz = p[o], p[o + 1], p[o + 2]


@njit(cache=True, error_model="numpy", _nrt=False, fastmath={"contract"})
def _chain_rnea(p, n, sR, sP, sW, qd, use_qd, g0, g1, g2, sT):
    """Joint forces without friction at qdd = 0 by eqs. 6.45-6.53 on the geometry in p (SerialChain._rnea,
    same order): V(q, qd) with use_qd and no gravity, G(q) without qd and the base accelerated by (g0, g1, g2).
    The joint forces go to p[sT:sT + n].
    """
    # frame i's omega, omega_dot, v_dot at sW + 9 i (i = 0..n), F, N of link i at sW + 9 (n + 1) + 6 (i - 1)
    w0 = sW
    for j in range(9):
        p[w0 + j] = 0.0
    p[w0 + 6] = g0; p[w0 + 7] = g1; p[w0 + 8] = g2
    for i in range(n):
        r = sR + 9 * i
        o = sP + 3 * i
        a = sW + 9 * i
        c = sW + 9 * (i + 1)
        wx, wy, wz = p[a], p[a + 1], p[a + 2]
        ax, ay, az = p[a + 3], p[a + 4], p[a + 5]
        vx, vy, vz = p[a + 6], p[a + 7], p[a + 8]
        px, py, pz = p[o], p[o + 1], p[o + 2]
        # omega_dot x P + omega x (omega x P) + v_dot, in frame i
        cx = wy * pz - wz * py; cy = wz * px - wx * pz; cz = wx * py - wy * px
        ux = ay * pz - az * py + (wy * cz - wz * cy) + vx
        uy = az * px - ax * pz + (wz * cx - wx * cz) + vy
        uz = ax * py - ay * px + (wx * cy - wy * cx) + vz
        # ^{i+1}_i R = R^T: row m of R^T is column m of R
        nwx = p[r] * wx + p[r + 3] * wy + p[r + 6] * wz
        nwy = p[r + 1] * wx + p[r + 4] * wy + p[r + 7] * wz
        nwz = p[r + 2] * wx + p[r + 5] * wy + p[r + 8] * wz
        nax = p[r] * ax + p[r + 3] * ay + p[r + 6] * az
        nay = p[r + 1] * ax + p[r + 4] * ay + p[r + 7] * az
        naz = p[r + 2] * ax + p[r + 5] * ay + p[r + 8] * az
        nvx = p[r] * ux + p[r + 3] * uy + p[r + 6] * uz
        nvy = p[r + 1] * ux + p[r + 4] * uy + p[r + 7] * uz
        nvz = p[r + 2] * ux + p[r + 5] * uy + p[r + 8] * uz
        dq = qd[i] if use_qd else 0.0
        b = CHAIN_HEAD + CHAIN_LINK * i
        if p[b] > 0.5:   # revolute: eqs. 6.45, 6.46
            p[c] = nwx; p[c + 1] = nwy; p[c + 2] = nwz + dq
            p[c + 3] = nax + nwy * dq; p[c + 4] = nay - nwx * dq; p[c + 5] = naz
            p[c + 6] = nvx; p[c + 7] = nvy; p[c + 8] = nvz
        else:            # prismatic: the sliding's Coriolis term 2 omega x d_dot Z (qdd = 0)
            p[c] = nwx; p[c + 1] = nwy; p[c + 2] = nwz
            p[c + 3] = nax; p[c + 4] = nay; p[c + 5] = naz
            p[c + 6] = nvx + 2.0 * nwy * dq; p[c + 7] = nvy - 2.0 * nwx * dq; p[c + 8] = nvz
    sF = sW + 9 * (n + 1)
    for i in range(1, n + 1):
        b = CHAIN_HEAD + CHAIN_LINK * (i - 1)
        a = sW + 9 * i
        wx, wy, wz = p[a], p[a + 1], p[a + 2]
        ax, ay, az = p[a + 3], p[a + 4], p[a + 5]
        m = p[b + 6]
        px, py, pz = p[b + 7], p[b + 8], p[b + 9]
        cx = wy * pz - wz * py; cy = wz * px - wx * pz; cz = wx * py - wy * px
        vcx = ay * pz - az * py + (wy * cz - wz * cy) + p[a + 6]   # eq. 6.48
        vcy = az * px - ax * pz + (wz * cx - wx * cz) + p[a + 7]
        vcz = ax * py - ay * px + (wx * cy - wy * cx) + p[a + 8]
        f = sF + 6 * (i - 1)
        p[f] = m * vcx; p[f + 1] = m * vcy; p[f + 2] = m * vcz     # eq. 6.49
        I = b + 10
        iwx = p[I] * wx + p[I + 1] * wy + p[I + 2] * wz
        iwy = p[I + 3] * wx + p[I + 4] * wy + p[I + 5] * wz
        iwz = p[I + 6] * wx + p[I + 7] * wy + p[I + 8] * wz
        p[f + 3] = p[I] * ax + p[I + 1] * ay + p[I + 2] * az + (wy * iwz - wz * iwy)   # eq. 6.50
        p[f + 4] = p[I + 3] * ax + p[I + 4] * ay + p[I + 5] * az + (wz * iwx - wx * iwz)
        p[f + 5] = p[I + 6] * ax + p[I + 7] * ay + p[I + 8] * az + (wx * iwy - wy * iwx)
    _chain_inward(p, n, sR, sP, sF, sT)


@njit(cache=True, error_model="numpy", _nrt=False)
def _chain_offsets(n):
    """Where the scratch after a chain's n links starts: the rotations (9 n), the origins (3 n), the
    Newton-Euler iterates (9 (n + 1), then F, N: 6 n; the composite bodies reuse them) and n torques."""
    sR = CHAIN_HEAD + CHAIN_LINK * n
    sP = sR + 9 * n
    sW = sP + 3 * n
    sT = sW + 9 * (n + 1) + 6 * n
    return sR, sP, sW, sT


@njit(cache=True, error_model="numpy", _nrt=False, fastmath={"contract"})
def _chain_crba(p, n, sR, sP, sC, M):
    """M(q) by the composite-rigid-body algorithm, on the geometry in p (what Newton-Euler with qd = 0 and
    qdd = e_j gives column by column, in about a third of the operations).

    With qd = 0 and only joint j accelerating, links j..n move as one rigid body: their composite (mass m,
    first moment h and inertia J about frame j's origin, in frame j, built outward-in at p[sC + 13 (j - 1)])
    needs the force f = z x h and moment J z (revolute; a prismatic joint: f = m z, moment h x z), which
    the inward iteration (eqs. 6.51-6.53 without links of their own) carries to the joints below.
    """
    cm = 0.0
    hx = hy = hz = 0.0
    j00 = j01 = j02 = j11 = j12 = j22 = 0.0
    for k in range(n, 0, -1):
        if k < n:  # the composite of links k+1..n into frame k: h' = R h + m P, J' = R J R^T moved to frame k's origin
            r = sR + 9 * k
            o = sP + 3 * k
            r0, r1, r2, r3, r4, r5, r6, r7, r8 = (p[r], p[r + 1], p[r + 2], p[r + 3], p[r + 4], p[r + 5],
                                                  p[r + 6], p[r + 7], p[r + 8])
            px, py, pz = p[o], p[o + 1], p[o + 2]
            ux = r0 * hx + r1 * hy + r2 * hz
            uy = r3 * hx + r4 * hy + r5 * hz
            uz = r6 * hx + r7 * hy + r8 * hz
            # A = R J, then the upper triangle of R J R^T (J is symmetric: six entries carry it)
            a00 = r0 * j00 + r1 * j01 + r2 * j02; a01 = r0 * j01 + r1 * j11 + r2 * j12; a02 = r0 * j02 + r1 * j12 + r2 * j22
            a10 = r3 * j00 + r4 * j01 + r5 * j02; a11 = r3 * j01 + r4 * j11 + r5 * j12; a12 = r3 * j02 + r4 * j12 + r5 * j22
            a20 = r6 * j00 + r7 * j01 + r8 * j02; a21 = r6 * j01 + r7 * j11 + r8 * j12; a22 = r6 * j02 + r7 * j12 + r8 * j22
            b00 = a00 * r0 + a01 * r1 + a02 * r2; b01 = a00 * r3 + a01 * r4 + a02 * r5; b02 = a00 * r6 + a01 * r7 + a02 * r8
            b11 = a10 * r3 + a11 * r4 + a12 * r5; b12 = a10 * r6 + a11 * r7 + a12 * r8
            b22 = a20 * r6 + a21 * r7 + a22 * r8
            # parallel axes: J_new = J + (2 u.P + m |P|^2) 1 - (u P^T + P u^T) - m P P^T
            dg = 2.0 * (ux * px + uy * py + uz * pz) + cm * (px * px + py * py + pz * pz)
            j00 = b00 + dg - 2.0 * ux * px - cm * px * px
            j11 = b11 + dg - 2.0 * uy * py - cm * py * py
            j22 = b22 + dg - 2.0 * uz * pz - cm * pz * pz
            j01 = b01 - (ux * py + px * uy) - cm * px * py
            j02 = b02 - (ux * pz + px * uz) - cm * px * pz
            j12 = b12 - (uy * pz + py * uz) - cm * py * pz
            hx, hy, hz = ux + cm * px, uy + cm * py, uz + cm * pz
        # link k itself: mass m at c, inertia I about its centre of mass: J = I + m (|c|^2 1 - c c^T), h = m c
        b = CHAIN_HEAD + CHAIN_LINK * (k - 1)
        m = p[b + 6]
        cx, cy, cz = p[b + 7], p[b + 8], p[b + 9]
        I = b + 10
        cc = cx * cx + cy * cy + cz * cz
        j00 += p[I] + m * (cc - cx * cx); j01 += p[I + 1] - m * cx * cy; j02 += p[I + 2] - m * cx * cz
        j11 += p[I + 4] + m * (cc - cy * cy); j12 += p[I + 5] - m * cy * cz
        j22 += p[I + 8] + m * (cc - cz * cz)   # the packed inertia is symmetric (SerialChain._setup)
        hx += m * cx; hy += m * cy; hz += m * cz
        cm += m
        c = sC + 13 * (k - 1)
        p[c] = cm; p[c + 1] = hx; p[c + 2] = hy; p[c + 3] = hz
        p[c + 4] = j02; p[c + 5] = j12; p[c + 6] = j22   # J z, the only column of J the columns need
    for j in range(n, 0, -1):
        c = sC + 13 * (j - 1)
        if p[CHAIN_HEAD + CHAIN_LINK * (j - 1)] > 0.5:
            fx, fy, fz = -p[c + 2], p[c + 1], 0.0           # z x h
            nx, ny, nz = p[c + 4], p[c + 5], p[c + 6]       # J z
            M[j - 1, j - 1] = nz
        else:
            fx, fy, fz = 0.0, 0.0, p[c]                     # m z
            nx, ny, nz = p[c + 2], -p[c + 1], 0.0           # h x z
            M[j - 1, j - 1] = fz
        for i in range(j - 1, 0, -1):  # to frame i (eqs. 6.51, 6.52 with no force of link i's own)
            r = sR + 9 * i
            o = sP + 3 * i
            rfx, rfy, rfz = _rotate(p, r, fx, fy, fz)
            rnx, rny, rnz = _rotate(p, r, nx, ny, nz)
            ox, oy, oz = p[o], p[o + 1], p[o + 2]
            fx, fy, fz = rfx, rfy, rfz
            nx = rnx + (oy * rfz - oz * rfy)
            ny = rny + (oz * rfx - ox * rfz)
            nz = rnz + (ox * rfy - oy * rfx)
            x = nz if p[CHAIN_HEAD + CHAIN_LINK * (i - 1)] > 0.5 else fz   # eq. 6.53
            M[i - 1, j - 1] = x
            M[j - 1, i - 1] = x


@njit(cache=True, error_model="numpy", _nrt=False, fastmath={"contract"})
def _chain_terms(p, q, qd, M, V, G, S):
    """M (the composite-rigid-body algorithm), V, G (Newton-Euler, eqs. 6.45-6.53) and the viscous S of a
    serial chain."""
    n = int(p[0])
    sR, sP, sW, sT = _chain_offsets(n)
    _chain_geometry(p, q, n, sR, sP)
    _chain_crba(p, n, sR, sP, sW, M)
    _chain_rnea(p, n, sR, sP, sW, qd, True, 0.0, 0.0, 0.0, sT)
    for i in range(n):
        V[i] = p[sT + i]
    _chain_rnea(p, n, sR, sP, sW, qd, False, -p[1], -p[2], -p[3], sT)
    for i in range(n):
        G[i] = p[sT + i]
        S[i] = p[CHAIN_HEAD + CHAIN_LINK * i + 19] * qd[i]


@njit(cache=True, error_model="numpy", _nrt=False, fastmath={"contract"})
def _chain_plant(p, q, qd, M, B, S):
    """What the plant's acceleration needs: M, the bias B = V + G in one Newton-Euler pass (qd and gravity
    together, qdd = 0) instead of two, and S."""
    n = int(p[0])
    sR, sP, sW, sT = _chain_offsets(n)
    _chain_geometry(p, q, n, sR, sP)
    _chain_crba(p, n, sR, sP, sW, M)
    _chain_rnea(p, n, sR, sP, sW, qd, True, -p[1], -p[2], -p[3], sT)
    for i in range(n):
        B[i] = p[sT + i]
        S[i] = p[CHAIN_HEAD + CHAIN_LINK * i + 19] * qd[i]


def chain_scratch(n: int) -> int:
    """Floats of scratch a chain of n links needs after its parameters."""
    return _chain_offsets(n)[3] + n - (CHAIN_HEAD + CHAIN_LINK * n)


@njit(cache=True, error_model="numpy", _nrt=False)
def lu_solve(A, b, out, W):
    """Solve A x = b by Gaussian elimination with partial pivoting (what LAPACK's gesv does).

    ``W`` is an (n, n + 1) scratch array. Summation order differs from the
    blocked LAPACK routine, so results agree to a few ulps, not bitwise.
    """
    n = b.shape[0]
    for i in range(n):
        for j in range(n):
            W[i, j] = A[i, j]
        W[i, n] = b[i]
    for k in range(n):
        piv = k
        big = abs(W[k, k])
        for i in range(k + 1, n):
            if abs(W[i, k]) > big:
                big = abs(W[i, k])
                piv = i
        if piv != k:
            for j in range(n + 1):
                tmp = W[k, j]
                W[k, j] = W[piv, j]
                W[piv, j] = tmp
        for i in range(k + 1, n):
            f = W[i, k] / W[k, k]
            for j in range(k + 1, n + 1):
                W[i, j] -= f * W[k, j]
    for i in range(n - 1, -1, -1):
        acc = W[i, n]
        for j in range(i + 1, n):
            acc -= W[i, j] * out[j]
        out[i] = acc / W[i, i]


@njit(cache=True, error_model="numpy", _nrt=False, fastmath={"contract"})
def _ldl_solve(M, rhs, out, W):
    """M^-1 rhs for a symmetric M (n >= 2) by LDL^T; ERR_SINGULAR unless M is positive definite.

    M is positive definite iff every pivot d_j > 0 (the test np.linalg.cholesky makes, without its
    square roots), and the factors solve M x = rhs directly."""
    n = rhs.shape[0]
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d -= W[j, k] * W[j, k] * W[k, k]
        if not (d > 0.0):
            return ERR_SINGULAR
        W[j, j] = d
        for i in range(j + 1, n):
            acc = M[i, j]
            for k in range(j):
                acc -= W[i, k] * W[j, k] * W[k, k]
            W[i, j] = acc / d
    for i in range(n):  # L y = rhs
        acc = rhs[i]
        for k in range(i):
            acc -= W[i, k] * out[k]
        out[i] = acc
    for i in range(n):
        out[i] = out[i] / W[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y / d
        acc = out[i]
        for k in range(i + 1, n):
            acc -= W[k, i] * out[k]
        out[i] = acc
    return 0


@njit(cache=True, error_model="numpy", _nrt=False, fastmath={"contract"})
def solve_mass(M, rhs, out, W):
    """M^-1 rhs with the checks of Model.solve_mass; returns ERR_SINGULAR or 0."""
    n = rhs.shape[0]
    if n == 1:
        scale = 1.0  # max(1.0, |rhs|) as Python's max computes it (a NaN rhs gives 1.0)
        if abs(rhs[0]) > 1.0:
            scale = abs(rhs[0])
        m = M[0, 0]
        if not (m > 1e-12 * scale) or not math.isfinite(m):
            return ERR_SINGULAR
        out[0] = rhs[0] / m
        return 0
    symmetric = True
    for i in range(n):
        for j in range(i):
            if M[i, j] != M[j, i]:
                symmetric = False
    if symmetric:
        return _ldl_solve(M, rhs, out, W)
    # Cholesky of the symmetric part: the positive-definiteness test of np.linalg.cholesky.
    for j in range(n):
        for i in range(j, n):
            acc = 0.5 * (M[i, j] + M[j, i])
            for k in range(j):
                acc -= W[i, k] * W[j, k]
            if i == j:
                if not (acc > 0.0):
                    return ERR_SINGULAR
                W[j, j] = math.sqrt(acc)
            else:
                W[i, j] = acc / W[j, j]
    lu_solve(M, rhs, out, W)
    return 0


@njit(cache=True, error_model="numpy")
def karnopp(M, S, c, qd, applied, sv, f, stuck, KI, KA, KV):
    """Karnopp stick-slip friction (app.sim.simulator.karnopp_friction) into ``f``; marks ``stuck``.

    M and S must already hold the terms at (q, qd). Returns True if any joint is stuck.
    """
    n = qd.shape[0]
    nband = 0
    for i in range(n):
        f[i] = S[i] + c[i] * sign(qd[i])
        stuck[i] = abs(qd[i]) < sv and c[i] > 0
        if stuck[i]:
            nband += 1
    if nband == 0:
        return False
    for _ in range(nband):
        free = KI[0]
        held = KI[1]
        nf = 0
        ns = 0
        for i in range(n):
            if stuck[i]:
                held[ns] = i
                ns += 1
            else:
                free[nf] = i
                nf += 1
        hold = KV[0]
        if nf > 0:
            A = KA[:nf, :nf]
            r = KV[1, :nf]
            for a in range(nf):
                r[a] = applied[free[a]] - f[free[a]]
                for b in range(nf):
                    A[a, b] = M[free[a], free[b]]
            qdd_free = KV[2, :nf]
            lu_solve(A, r, qdd_free, KA[:nf, n:n + nf + 1])
            for a in range(ns):
                acc = 0.0
                for b in range(nf):
                    acc += M[held[a], free[b]] * qdd_free[b]
                hold[a] = applied[held[a]] - acc
        else:
            for a in range(ns):
                hold[a] = applied[held[a]]
        anybreak = False
        for a in range(ns):
            i = held[a]
            needed = hold[a] - S[i]
            if abs(needed) > c[i]:
                anybreak = True
        if not anybreak:
            for a in range(ns):
                f[held[a]] = hold[a]
            return ns > 0
        remaining = 0
        for a in range(ns):
            i = held[a]
            needed = hold[a] - S[i]
            if abs(needed) > c[i]:
                f[i] = S[i] + c[i] * sign(needed)
                stuck[i] = False
            else:
                remaining += 1
        if remaining == 0:
            break
    any_stuck = False
    for i in range(n):
        any_stuck = any_stuck or stuck[i]
    return any_stuck


@njit(cache=True, error_model="numpy", _nrt=False)
def acceleration(code, p, c, has_coulomb, q, qd, taud, sv, M, V, G, S, applied, f, stuck, KI, KA, KV, W, out,
                 known=False):
    """qdd of the true plant with Karnopp friction (simulator._acceleration); returns an error code.

    ``taud`` is tau + tau_d. On return ``applied`` holds tau + tau_d - V - G. ``known``: a chain's M, V + G
    and S at (q, qd) are in M, V, S already (the control law just evaluated them with the plant's parameters).
    """
    n = q.shape[0]
    if code == 11:  # a serial chain: V + G in one pass (V holds it, G is left zero)
        if not known:
            _chain_plant(p, q, qd, M, V, S)
        bad = 0
        for i in range(n):
            G[i] = 0.0
            applied[i] = taud[i] - V[i]
    else:
        bad = terms(code, p, q, qd, M, V, G, S)
        for i in range(n):
            applied[i] = taud[i] - V[i] - G[i]
    if has_coulomb:
        karnopp(M, S, c, qd, applied, sv, f, stuck, KI, KA, KV)
    else:
        for i in range(n):
            f[i] = S[i]  # + 0 * sgn(qd): c = 0 on every joint
    if bad:
        return ERR_DOMAIN
    for i in range(n):
        f[i] = applied[i] - f[i]
    if code == 11 and n > 1:  # _chain_crba writes M[i, j] and M[j, i] from one number: no symmetry test
        return _ldl_solve(M, f, out, W)
    return solve_mass(M, f, out, W)


# -- control laws ------------------------------------------------------------
@njit(cache=True, error_model="numpy", _nrt=False)
def _friction(ec, qd, S, out):
    """F-hat = smooth + c sgn(qd) (Model.friction), S already evaluated."""
    for i in range(qd.shape[0]):
        out[i] = S[i] + ec[i] * sign(qd[i])


@njit(cache=True, error_model="numpy", _nrt=False)
def _update_held(ecode, ep, q, qd, M, V, G, S, Mh, Bh, Ch, Gh, unit):
    """Dual rate: recompute M, B, C, G (configuration_space_terms) at q; returns the domain flag."""
    n = q.shape[0]
    for j in range(n):  # C[:, j] = V(q, e_j)
        for i in range(n):
            unit[i] = 0.0
        unit[j] = 1.0
        terms(ecode, ep, q, unit, M, V, G, S)
        for i in range(n):
            Ch[i, j] = V[i]
    col = 0
    for a in range(n):  # B[:, (a, b)] = V(q, e_a + e_b) - C[:, a] - C[:, b]
        for b in range(a + 1, n):
            for i in range(n):
                unit[i] = 0.0
            unit[a] = 1.0
            unit[b] = 1.0
            terms(ecode, ep, q, unit, M, V, G, S)
            for i in range(n):
                Bh[i, col] = V[i] - Ch[i, a] - Ch[i, b]
            col += 1
    bad = terms(ecode, ep, q, qd, M, V, G, S)
    for i in range(n):
        Gh[i] = G[i]
        for j in range(n):
            Mh[i, j] = M[i, j]
    return bad


@njit(cache=True, error_model="numpy", _nrt=False)
def control(code, t, q, qd, q_d, qd_d, qdd_d, ecode, ep, ec, K, fl, ist, integ, Mh, Bh, Ch, Gh,
            M, V, G, S, w1, w2, w3, tau, sig):
    """One servo tick of law ``code``: fills ``tau`` and ``sig`` (3 x n); 1 on a domain error, else 0.

    ``ist`` (int64[4]) holds the dual-rate tick counters, ``integ`` the PID integrator.
    """
    n = q.shape[0]
    if code == 0 or code == 1 or code == 2:
        # Partitioned / computed torque: tau = alpha tau' + beta (eqs. 10.13-10.15).
        if code == 2 and ist[0] >= ist[2]:
            if _update_held(ecode, ep, q, qd, M, V, G, S, Mh, Bh, Ch, Gh, w3):
                return 1
            ist[3] = ist[0]
            ist[1] += 1
            ist[2] = math.ceil(ist[1] * fl[F_RATIO] - 1e-6)
        for i in range(n):
            w1[i] = qdd_d[i] + K[1, i] * (qd_d[i] - qd[i]) + K[0, i] * (q_d[i] - q[i])  # tau', eq. 10.15
        if ecode == 11 and code == 0:  # computed torque on a chain: beta needs V + G only (one pass, in V)
            _chain_plant(ep, q, qd, M, V, S)
            for i in range(n):
                G[i] = 0.0
            bad = 0
        else:
            bad = terms(ecode, ep, q, qd, M, V, G, S)
        if code == 0:
            if bad:
                return 1
            _friction(ec, qd, S, w2)
            for i in range(n):
                sig[1, i] = V[i] + G[i] + w2[i]  # beta = V + G + F
        elif code == 1:
            if bad:
                return 1
            _friction(ec, qd, S, w2)
            for i in range(n):
                b = G[i] + (V[i] if fl[F_USE_V] else 0.0)
                sig[1, i] = b + (w2[i] if fl[F_USE_F] else 0.0)
            if not fl[F_FULL_M]:
                for i in range(n):
                    for j in range(n):
                        if i != j:
                            M[i, j] = 0.0
        else:
            _friction(ec, qd, S, w2)
            col = 0
            for i in range(n):
                w3[i] = 0.0
            for a in range(n):  # B(q)[qd qd]
                for b in range(a + 1, n):
                    x = qd[a] * qd[b]
                    for i in range(n):
                        w3[i] += Bh[i, col] * x
                    col += 1
            for i in range(n):
                acc = 0.0
                for j in range(n):  # C(q)[qd^2]
                    acc += Ch[i, j] * (qd[j] * qd[j])
                sig[1, i] = w3[i] + acc + Gh[i] + w2[i]
            for i in range(n):
                for j in range(n):
                    M[i, j] = Mh[i, j]
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += M[i, j] * w1[j]
            tau[i] = acc + sig[1, i]
            sig[0, i] = w1[i]
        if code == 2:
            sig[2, 0] = (ist[0] - ist[3]) * fl[F_DT]
            ist[0] += 1
        return 0
    if code == 3 or code == 4:
        # Individual-joint PID, optional G-hat (eqs. 10.26-10.28), with the anti-windup of PID.compute.
        if code == 4:
            terms(ecode, ep, q, qd, M, V, G, S)
        any_wind = False
        for i in range(n):
            e = q_d[i] - q[i]
            pd = K[1, i] * (qd_d[i] - qd[i]) + K[0, i] * e + (qdd_d[i] if fl[F_USE_QDD] else 0.0)
            beta = G[i] if code == 4 else 0.0
            integral = integ[i] + e * fl[F_DT]
            if fl[F_HAS_ILIM]:
                integral = min(max(integral, -K[3, i]), K[3, i])
            tau_p = pd + K[2, i] * integral
            if fl[F_HAS_TLIM]:
                tt = tau_p + beta
                if abs(tt) > K[4, i] and sign(e) == sign(tt):
                    any_wind = True
                    w1[i] = 1.0
                else:
                    w1[i] = 0.0
            w2[i] = pd
            w3[i] = integral
            sig[0, i] = tau_p
            sig[1, i] = beta
        if any_wind:
            for i in range(n):
                if w1[i] == 1.0:
                    w3[i] = integ[i]
                    sig[0, i] = w2[i] + K[2, i] * w3[i]
        for i in range(n):
            integ[i] = w3[i]
            sig[2, i] = w3[i]
            tt = sig[0, i] + sig[1, i]
            if fl[F_HAS_TLIM]:
                tt = min(max(tt, -K[4, i]), K[4, i])
            tau[i] = tt
        return 0
    if code == 5:
        # PD + gravity regulator (eq. 10.45); K[1] holds kd.
        terms(ecode, ep, q, qd, M, V, G, S)
        for i in range(n):
            sig[0, i] = K[0, i] * (q_d[i] - q[i]) - K[1, i] * qd[i]
            sig[1, i] = G[i]
            tau[i] = sig[0, i] + G[i]
        return 0
    if code == 6:
        # Feedforward (Fig. 10.6): inverse dynamics of the estimate along the path + PD.
        if terms(ecode, ep, q_d, qd_d, M, V, G, S):
            return 1
        _friction(ec, qd_d, S, w2)
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += M[i, j] * qdd_d[j]
            sig[1, i] = acc + (V[i] + G[i] + w2[i])
            sig[0, i] = K[1, i] * (qd_d[i] - qd[i]) + K[0, i] * (q_d[i] - q[i])
            tau[i] = sig[1, i] + sig[0, i]
        return 0
    if code == 7 or code == 8:
        # Exercises 10.11-10.14: mass-matrix weighted regulators.
        if terms(ecode, ep, q, qd, M, V, G, S):
            return 1
        for i in range(n):
            w1[i] = K[1, i] * qd[i]
        for i in range(n):
            sig[1, i] = G[i]
            if code == 7:
                acc = 0.0
                for j in range(n):
                    acc += M[i, j] * w1[j]
                sig[0, i] = K[0, i] * (q_d[i] - q[i]) - acc
            else:
                sig[0, i] = K[0, i] * (q_d[i] - q[i]) - w1[i]
        for i in range(n):
            if code == 7:
                tau[i] = sig[0, i] + G[i]
            else:
                acc = 0.0
                for j in range(n):
                    acc += M[i, j] * sig[0, j]
                tau[i] = acc + G[i]
        return 0
    if code == 9:
        # Exercise 10.15: PD without a model.
        for i in range(n):
            sig[0, i] = K[0, i] * (q_d[i] - q[i]) - K[1, i] * qd[i]
            sig[1, i] = 0.0
            tau[i] = sig[0, i]
        return 0
    # code 10: open loop, a constant torque.
    for i in range(n):
        sig[0, i] = 0.0
        sig[1, i] = K[5, i]
        tau[i] = K[5, i]
    return 0


# -- the loop ----------------------------------------------------------------
@njit(cache=True, _nrt=False)
def _keep(errstate, q, qd, taud):
    """Remember the arguments of a failing acceleration, for the error message."""
    for i in range(q.shape[0]):
        errstate[0, i] = q[i]; errstate[1, i] = qd[i]; errstate[2, i] = taud[i]


@njit(cache=True, error_model="numpy")
def _settle(code, p, c, q, qd, v_before, taud, sv, M, V, G, S, applied, f, stuck, KI, KA, KV):
    """Zero the velocity of Coulomb joints that reversed or are held by stiction (simulator._settle)."""
    n = q.shape[0]
    inband = False
    for i in range(n):
        if c[i] > 0 and v_before[i] * qd[i] < 0:
            qd[i] = 0.0
        if abs(qd[i]) < sv and c[i] > 0:
            inband = True
    if inband:
        terms(code, p, q, qd, M, V, G, S)
        for i in range(n):
            applied[i] = taud[i] - V[i] - G[i]
        karnopp(M, S, c, qd, applied, sv, f, stuck, KI, KA, KV)
        for i in range(n):
            if stuck[i]:
                qd[i] = 0.0


@njit(cache=True, error_model="numpy")
def run_loop(mcode, mp, mc, ecode, ep, ec, has_coulomb, ccode, K, fl, q0, qd0, t, dt, substeps, delay,
             qdes, qddes, qdddes, has_noise, noise, std_q, std_qd, has_dist, D, sv, max_state,
             qs, qds, qdds, taus, sigs, info, errstate):
    """Run the closed loop; fills the record arrays and ``info`` (see module doc)."""
    n = q0.shape[0]
    n_ticks = t.shape[0] - 1
    npairs = max(1, n * (n - 1) // 2)
    # scratch, allocated once
    M = np.empty((n, n)); V = np.empty(n); G = np.empty(n); S = np.empty(n)
    W = np.empty((n, n + 1)); applied = np.empty(n); f = np.empty(n)
    stuck = np.zeros(n, dtype=np.bool_)
    KI = np.zeros((2, n), dtype=np.int64); KA = np.zeros((n, 2 * n + 1)); KV = np.zeros((3, n))  # Karnopp's
    w1 = np.empty(n); w2 = np.empty(n); w3 = np.empty(n)
    ist = np.zeros(4, dtype=np.int64); integ = np.zeros(n)
    Mh = np.zeros((n, n)); Bh = np.zeros((n, npairs)); Ch = np.zeros((n, n)); Gh = np.zeros(n)
    q = q0.copy(); qd = qd0.copy()
    qm = np.empty(n); qdm = np.empty(n)
    cmd = np.empty(n); sig = np.zeros((3, n)); tau = np.zeros(n); pending = np.zeros(n)
    taud = np.empty(n)
    kq = np.empty((4, n)); kv = np.empty((4, n)); qs_ = np.empty(n); vb = np.empty(n)
    # 1-D copies of the rows the tick reads: no array views (and their reference counting) in the loop
    vs_ = np.empty(n); acc_ = np.empty(n); qdk = np.empty(n); qddk = np.empty(n); qdddk = np.empty(n)
    h = dt / substeps
    half = 0.5 * h
    h6 = h / 6.0
    # Computed torque on a chain whose model is the plant's own (the same parameters) and sees the exact
    # state: the M(q) and V + G it evaluates each tick are the plant's at that state, which the tick's
    # first RK4 stage needs. That stage reuses them (the same function of the same numbers: same bits).
    known = False
    if mcode == 11 and ecode == 11 and ccode == 0 and not has_noise:
        known = True
        for j in range(CHAIN_HEAD + CHAIN_LINK * n):
            if mp[j] != ep[j]:
                known = False
    info[0] = 0
    info[1] = n_ticks
    for k in range(n_ticks + 1):
        tk = t[k]
        # --- the controller's tick ---------------------------------------------
        if has_noise:
            for i in range(n):
                qm[i] = q[i] + std_q[i] * noise[k, 0, i]
                qdm[i] = qd[i] + std_qd[i] * noise[k, 1, i]
        else:
            for i in range(n):
                qm[i] = q[i]
                qdm[i] = qd[i]
        for i in range(n):
            qdk[i] = qdes[k, i]; qddk[i] = qddes[k, i]; qdddk[i] = qdddes[k, i]
        err = control(ccode, tk, qm, qdm, qdk, qddk, qdddk, ecode, ep, ec, K, fl, ist,
                      integ, Mh, Bh, Ch, Gh, M, V, G, S, w1, w2, w3, cmd, sig)
        if err:
            info[0] = 1; info[1] = k - 1; info[2] = err
            for i in range(n):
                errstate[0, i] = qm[i]; errstate[1, i] = qdm[i]
            return
        finite = True
        for i in range(n):
            if not math.isfinite(cmd[i]):
                finite = False
        if not finite:
            info[0] = 2; info[1] = k - 1
            for i in range(n):
                errstate[2, i] = cmd[i]
            return
        for i in range(n):
            if k < n_ticks or k == 0:  # the last tick starts no interval: the last torque stays held
                if delay:
                    tau[i] = pending[i]
                    pending[i] = cmd[i]
                else:
                    tau[i] = cmd[i]
            for j in range(3):
                sigs[k, j, i] = sig[j, i]
        # --- record the state and the held torque --------------------------------
        for i in range(n):
            qs[k, i] = q[i]; qds[k, i] = qd[i]; taus[k, i] = tau[i]
            taud[i] = tau[i] + D[k, 0, 0, i] if has_dist else tau[i]
        for i in range(n):
            kq[0, i] = qd[i]
        err = acceleration(mcode, mp, mc, has_coulomb, q, qd, taud, sv, M, V, G, S, applied, f, stuck,
                           KI, KA, KV, W, acc_, known)
        if err:
            info[0] = 3; info[1] = k - 1; info[2] = err
            for i in range(n):
                errstate[0, i] = q[i]; errstate[1, i] = qd[i]; errstate[2, i] = taud[i]
            return
        for i in range(n):
            kv[0, i] = acc_[i]
            qdds[k, i] = acc_[i]
        if k == n_ticks:
            return
        # --- integrate over [t_k, t_k+1) with tau held ----------------------------
        for s in range(substeps):
            # Classical RK4 stages (simulator._rk4_step); stage 0 of substep 0 is the acceleration
            # just recorded. kq[j] / kv[j] are the velocity / acceleration slopes of stage j.
            for st in range(4):
                if st == 0:
                    if s == 0:
                        continue
                    for i in range(n):
                        kq[0, i] = qd[i]
                        vs_[i] = qd[i]
                        qs_[i] = q[i]
                else:
                    a = half if st < 3 else h
                    for i in range(n):
                        kq[st, i] = qd[i] + a * kv[st - 1, i]
                        vs_[i] = kq[st, i]
                        qs_[i] = q[i] + a * kq[st - 1, i]
                if st != 2:  # stages 1 and 2 share the time ts + h/2
                    col = 0 if st == 0 else (1 if st == 1 else 2)
                    for i in range(n):
                        taud[i] = tau[i] + D[k, s, col, i] if has_dist else tau[i]
                err = acceleration(mcode, mp, mc, has_coulomb, qs_, vs_, taud, sv, M, V, G, S, applied, f,
                                   stuck, KI, KA, KV, W, acc_)
                if err:
                    _keep(errstate, qs_, vs_, taud)
                    break
                for i in range(n):
                    kv[st, i] = acc_[i]
            if err:
                break
            for i in range(n):
                vb[i] = qd[i]
                q[i] = q[i] + h6 * (kq[0, i] + 2.0 * kq[1, i] + 2.0 * kq[2, i] + kq[3, i])
                qd[i] = qd[i] + h6 * (kv[0, i] + 2.0 * kv[1, i] + 2.0 * kv[2, i] + kv[3, i])
            if has_coulomb:  # taud holds tau + tau_d(ts + h), the time _settle uses
                _settle(mcode, mp, mc, q, qd, vb, taud, sv, M, V, G, S, applied, f, stuck, KI, KA, KV)
        if err:
            info[0] = 4; info[1] = k; info[2] = err
            return
        # --- divergence ---------------------------------------------------------
        big = 0.0
        finite = True
        for i in range(n):
            if not (math.isfinite(q[i]) and math.isfinite(qd[i])):
                finite = False
            big = max(big, abs(q[i]), abs(qd[i]))
        if not finite or not big <= max_state:
            info[0] = 5; info[1] = k
            for i in range(n):
                errstate[0, i] = q[i]; errstate[1, i] = qd[i]
            return


# -- one entry point per model ------------------------------------------------------
# Each calls run_loop with the model code (and whether the plant has Coulomb
# friction) as *constants*, which numba types as literals: the model branches in
# every plant evaluation and the Karnopp branch are then pruned at compile time
# and the kernels inline (about twice as fast per evaluation as runtime
# branches). Each model therefore compiles (and caches) its own loop, on first
# use -- two for the models with a Coulomb parameter; the control law stays a
# runtime branch, so one compilation covers every law. The controller's
# estimate must be of the plant's class (always so for scenarios).


@njit(cache=True)
def _run_0(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for one_link_arm."""
    if has_coulomb:
        run_loop(0, mp, mc, 0, ep, ec, True, *args)
    else:
        run_loop(0, mp, mc, 0, ep, ec, False, *args)


@njit(cache=True)
def _run_1(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for two_link_arm."""
    if has_coulomb:
        run_loop(1, mp, mc, 1, ep, ec, True, *args)
    else:
        run_loop(1, mp, mc, 1, ep, ec, False, *args)


@njit(cache=True)
def _run_2(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for three_link_arm."""
    if has_coulomb:
        run_loop(2, mp, mc, 2, ep, ec, True, *args)
    else:
        run_loop(2, mp, mc, 2, ep, ec, False, *args)


@njit(cache=True)
def _run_3(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for mass_spring_block."""
    if has_coulomb:
        run_loop(3, mp, mc, 3, ep, ec, True, *args)
    else:
        run_loop(3, mp, mc, 3, ep, ec, False, *args)


@njit(cache=True)
def _run_4(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for two_mass_system (no Coulomb friction parameter)."""
    run_loop(4, mp, mc, 4, ep, ec, False, *args)


@njit(cache=True)
def _run_5(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for exercise_10_1 (no Coulomb friction parameter)."""
    run_loop(5, mp, mc, 5, ep, ec, False, *args)


@njit(cache=True)
def _run_6(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for exercise_10_2 (no Coulomb friction parameter)."""
    run_loop(6, mp, mc, 6, ep, ec, False, *args)


@njit(cache=True)
def _run_7(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for exercise_10_5 (no Coulomb friction parameter)."""
    run_loop(7, mp, mc, 7, ep, ec, False, *args)


@njit(cache=True)
def _run_8(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for exercise_10_10 (no Coulomb friction parameter)."""
    run_loop(8, mp, mc, 8, ep, ec, False, *args)


@njit(cache=True)
def _run_9(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for exercise_10_17 (no Coulomb friction parameter)."""
    run_loop(9, mp, mc, 9, ep, ec, False, *args)


@njit(cache=True)
def _run_10(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for exercise_10_18 (no Coulomb friction parameter)."""
    run_loop(10, mp, mc, 10, ep, ec, False, *args)


@njit(cache=True)
def _run_11(mp, mc, ep, ec, has_coulomb, *args):
    """run_loop for serial chains (serial_chain, puma_560)."""
    if has_coulomb:
        run_loop(11, mp, mc, 11, ep, ec, True, *args)
    else:
        run_loop(11, mp, mc, 11, ep, ec, False, *args)


#: model code -> its compiled loop.
RUNNERS = (_run_0, _run_1, _run_2, _run_3, _run_4, _run_5, _run_6, _run_7, _run_8, _run_9, _run_10, _run_11)
