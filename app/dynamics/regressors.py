"""Linear-in-the-parameters form of the arms' dynamics, for adaptive control (Section 10.9).

With the kinematics (link lengths) and g known, the rigid-body terms of
eq. 10.12 are linear in a few lumped inertial parameters theta::

    tau = M(q) qdd + V(q, qd) + G(q) [+ viscous qd] = Y(q, qd, qdd) theta

because M = sum_p theta_p M_p(q) and G = sum_p theta_p G_p(q), and V comes
from M. We write V = C(q, qd) qd with the Christoffel-symbol factorisation

    C_ij = sum_k Gamma_ijk qd_k,   Gamma_ijk = 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i),

for which Mdot - 2C is skew-symmetric (the matrix form of eq. 10.49). The
adaptive law of Slotine and Li needs the "filtered" regressor
Y(q, qd, qr_d, qr_dd) theta = M(q) qr_dd + C(q, qd) qr_d + G(q) [+ viscous qr_d],
with a reference velocity qr_d in place of qd where C multiplies it.

The parameters (lumped so that each is identifiable from joint torques)
-----------------------------------------------------------------------
* one-link arm: theta = [m'] with m' = m + payload (M = m' l^2, G = m' l g cos theta);
* two-link arm: theta = [m1 + m2', m2'], m2' = m2 + payload (the point masses of
  Sec. 6.7): M = (m1 + m2') M_a + m2' M_b, G likewise;
* three-link arm: theta = [m1 + mu, mu, s, I] with mu = m2 + m3 + mp (all mass
  at or beyond joint 3), s = m3 r3 + mp l3 (first moment of link 3 and the
  payload about joint 3) and I = izz3 + m3 r3^2 + mp l3^2 (their inertia about
  joint 3); see :class:`app.arms.three_link.ThreeLinkArm`.

A payload changes the last one (one-link), m2' (two-link) or mu, s and I
(three-link). With ``friction=True`` the joints' viscous coefficients are
appended to theta (Coulomb friction, discontinuous, is left out).

Other models
------------
For any other model :func:`regressor_for` falls back to a *scaling*
parametrisation of the given model: theta = [theta_M, theta_C, theta_G]
(and theta_F with ``friction=True``) multiplying its M, its velocity terms,
its G and its smooth friction, all 1 for the model itself. It is exact only
when the true system differs from the model by such scalings (e.g. every
mass scaled alike), but it lets the adaptive laws run on any plant. Its
C(q, qd) v is read off V by polarisation, 1/2 [V(qd + v) - V(qd) - V(v)],
which for a Lagrangian V is the Christoffel form.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.arms.base import InputError, Model, as_vector
from app.arms.one_link import OneLinkArm
from app.arms.three_link import ThreeLinkArm
from app.arms.two_link import TwoLinkArm

__all__ = ["Regressor", "ArmRegressor", "ScalingRegressor", "regressor_for", "theta_from_model", "coriolis_matrix"]


class Regressor:
    """Interface: tau = Y(q, qd, qdd) theta and the filtered Y(q, qd, qr_d, qr_dd) of Slotine and Li.

    Attributes ``n``, ``n_params``, ``param_names``, ``friction``; methods
    :meth:`theta`, :meth:`filtered`, ``__call__`` (the plain regressor),
    :meth:`mass_matrix` and :meth:`coriolis_matrix` for a parameter vector,
    :meth:`scale` (the parameters' magnitudes) and :meth:`project` (into the
    physically consistent set, optionally with a margin).
    """

    n: int
    n_params: int
    param_names: tuple[str, ...]
    friction: bool

    def theta(self, model: Model | None = None) -> np.ndarray:
        raise NotImplementedError

    def filtered(self, q: Any, qd: Any, qr_d: Any, qr_dd: Any) -> np.ndarray:
        raise NotImplementedError

    def __call__(self, q: Any, qd: Any, qdd: Any) -> np.ndarray:
        """Y(q, qd, qdd), n x p, with tau = Y theta (eq. 10.12 without Coulomb friction)."""
        return self.filtered(q, qd, qd, qdd)

    def mass_matrix(self, q: Any, theta: Any) -> np.ndarray:
        raise NotImplementedError

    def coriolis_matrix(self, q: Any, qd: Any, theta: Any = None) -> np.ndarray:
        raise NotImplementedError

    def scale(self) -> np.ndarray:
        """Typical magnitude of each parameter for the regressor's own model (> 0): the unit in which an
        adaptive law measures parameter errors (see the subclasses)."""
        return np.maximum(np.abs(self.theta()), 1e-12)

    def project(self, theta: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Move theta into the physically consistent set (see the subclasses), where M(q) > 0 for every q;
        ``margin`` in [0, 1) keeps it that fraction of the model's own values away from the boundary."""
        return theta


class ArmRegressor(Regressor):
    """tau = Y theta for one arm family with fixed geometry (lengths and g from ``model``).

    Parameters
    ----------
    model
        A one-, two- or three-link arm; only its geometry and g are kept (its
        inertial parameters give :meth:`theta` but are not built into Y).
    friction
        Append the viscous coefficients to theta.
    """

    def __init__(self, model: Model, friction: bool = False):
        if not isinstance(model, (OneLinkArm, TwoLinkArm, ThreeLinkArm)):
            raise InputError(f"no closed-form regressor for model {getattr(model, 'name', type(model).__name__)!r} "
                             "(available for one_link_arm, two_link_arm, three_link_arm); regressor_for gives "
                             "the scaling form for any model")
        self.model = model
        self.n = model.n
        self.friction = bool(friction)
        p = model.params
        if isinstance(model, OneLinkArm):
            self._kind, names = "one", ["m_tip"]
        elif isinstance(model, TwoLinkArm):
            self._kind, names = "two", ["m1_plus_m2", "m2"]
        else:
            self._kind, names = "three", ["m1_plus_mu", "mu", "s3", "I3"]
        self._geometry = (p.l if self._kind == "one" else p.l1, 0.0 if self._kind == "one" else p.l2, p.g)
        self.n_inertial = len(names)
        if self.friction:
            names += [f"viscous{j + 1}" for j in range(self.n)]
        self.param_names: tuple[str, ...] = tuple(names)
        self.n_params = len(names)

    # -- parameters -------------------------------------------------------------------------
    def theta(self, model: Model | None = None) -> np.ndarray:
        """The parameter vector of ``model`` (default: the one given at construction).

        Raises
        ------
        InputError
            If ``model`` is of another family or has other lengths or g (the
            regressor's geometry would not describe it).
        """
        m = self.model if model is None else model
        if type(m) is not type(self.model):
            raise InputError(f"theta: expected a {type(self.model).__name__}, got {type(m).__name__}")
        p = m.params
        if self._kind == "one":
            if (p.l, p.g) != (self._geometry[0], self._geometry[2]):
                raise InputError("theta: the model's l or g differ from the regressor's geometry")
            th = [p.m + p.payload_mass]
            visc = [p.v]
        elif self._kind == "two":
            if (p.l1, p.l2, p.g) != self._geometry:
                raise InputError("theta: the model's l1, l2 or g differ from the regressor's geometry")
            m2 = p.m2 + p.payload_mass
            th = [p.m1 + m2, m2]
            visc = list(p.viscous)
        else:
            if (p.l1, p.l2, p.g) != self._geometry:
                raise InputError("theta: the model's l1, l2 or g differ from the regressor's geometry")
            mu = p.m2 + p.m3 + p.payload_mass
            s = p.m3 * p.r3 + p.payload_mass * p.l3
            inertia = p.izz3 + p.m3 * p.r3**2 + p.payload_mass * p.l3**2
            th = [p.m1 + mu, mu, s, inertia]
            visc = list(p.viscous)
        return np.array(th + (visc if self.friction else []), dtype=float)

    # -- the basis --------------------------------------------------------------------------
    def basis(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """M_p(q) (p, n, n), dM_p/dq_k (p, k, n, n) and G_p(q) (p, n) for the inertial parameters."""
        l1, l2, g = self._geometry
        n = self.n
        if self._kind == "one":
            c1 = math.cos(q[0])
            return np.array([[[l1 * l1]]]), np.zeros((1, 1, 1, 1)), np.array([[l1 * g * c1]])
        if self._kind == "two":
            c1, c2, s2 = math.cos(q[0]), math.cos(q[1]), math.sin(q[1])
            c12 = math.cos(q[0] + q[1])
            mb = np.array([[[l1 * l1, 0.0], [0.0, 0.0]],
                           [[l2 * l2 + 2 * l1 * l2 * c2, l2 * l2 + l1 * l2 * c2], [l2 * l2 + l1 * l2 * c2, l2 * l2]]])
            dmb = np.zeros((2, 2, 2, 2))
            h = l1 * l2 * s2
            dmb[1, 1] = [[-2 * h, -h], [-h, 0.0]]
            gb = np.array([[l1 * g * c1, 0.0], [l2 * g * c12, l2 * g * c12]])
            return mb, dmb, gb
        c1, c2, c3 = math.cos(q[0]), math.cos(q[1]), math.cos(q[2])
        s2, s3 = math.sin(q[1]), math.sin(q[2])
        c12, c23, s23 = math.cos(q[0] + q[1]), math.cos(q[1] + q[2]), math.sin(q[1] + q[2])
        c123 = math.cos(q[0] + q[1] + q[2])
        a, b = l2 * l2, l1 * l2
        m_mu = np.array([[a + 2 * b * c2, a + b * c2, 0.0], [a + b * c2, a, 0.0], [0.0, 0.0, 0.0]])
        u, w = l2 * c3, l1 * c23
        m_s = np.array([[2 * u + 2 * w, 2 * u + w, u + w], [2 * u + w, 2 * u, u], [u + w, u, 0.0]])
        mb = np.array([np.diag([l1 * l1, 0.0, 0.0]), m_mu, m_s, np.ones((3, 3))])
        dmb = np.zeros((4, 3, 3, 3))
        dmb[1, 1] = [[-2 * b * s2, -b * s2, 0.0], [-b * s2, 0.0, 0.0], [0.0, 0.0, 0.0]]
        du, dw = -l2 * s3, -l1 * s23          # d(l2 c3)/dq3 and d(l1 c23)/dq2 = d(l1 c23)/dq3
        dmb[2, 1] = [[2 * dw, dw, dw], [dw, 0.0, 0.0], [dw, 0.0, 0.0]]
        dmb[2, 2] = [[2 * du + 2 * dw, 2 * du + dw, du + dw], [2 * du + dw, 2 * du, du], [du + dw, du, 0.0]]
        gb = np.array([[g * l1 * c1, 0.0, 0.0], [g * l2 * c12, g * l2 * c12, 0.0], [g * c123] * 3, [0.0] * n])
        return mb, dmb, gb

    @staticmethod
    def _christoffel(dmb: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C_p(q, qd) for each parameter: 1/2 sum_k (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k."""
        # dmb[p, k, i, j] = dM_ij/dq_k
        a = np.tensordot(dmb, qd, axes=([1], [0]))     # a[p, i, j] = sum_k dM_ij/dq_k qd_k
        b = np.tensordot(dmb, qd, axes=([3], [0]))     # b[p, i, j] = sum_k dM_jk/dq_i qd_k
        return 0.5 * (a + b.transpose(0, 2, 1) - b)

    # -- regressors -------------------------------------------------------------------------
    def filtered(self, q: Any, qd: Any, qr_d: Any, qr_dd: Any) -> np.ndarray:
        """Y(q, qd, qr_d, qr_dd), n x p: Y theta = M qr_dd + C(q, qd) qr_d + G [+ viscous qr_d]."""
        n = self.n
        q, qd = as_vector(q, n, "q"), as_vector(qd, n, "qd")
        qr_d, qr_dd = as_vector(qr_d, n, "qr_d"), as_vector(qr_dd, n, "qr_dd")
        mb, dmb, gb = self.basis(q)
        cb = self._christoffel(dmb, qd)
        y = (mb @ qr_dd + cb @ qr_d + gb).T
        if self.friction:
            y = np.hstack([y, np.diag(qr_d)])
        return y

    def coriolis_matrix(self, q: Any, qd: Any, theta: Any = None) -> np.ndarray:
        """C(q, qd) with V = C qd and Mdot - 2C skew-symmetric (Christoffel symbols), for theta."""
        q, qd = as_vector(q, self.n, "q"), as_vector(qd, self.n, "qd")
        th = self.theta() if theta is None else as_vector(theta, self.n_params, "theta")
        _, dmb, _ = self.basis(q)
        return np.einsum("p,pij->ij", th[: self.n_inertial], self._christoffel(dmb, qd))

    def scale(self) -> np.ndarray:
        """Magnitudes of the model's parameters: |theta| but sqrt(mu I) for s (its consistency bound
        |s| < sqrt(mu I); the book's link 3 has s = 0) and, for a viscous coefficient, at least M_jj(0) / 1 s."""
        th = self.theta()
        sc = np.abs(th)
        if self._kind == "three":
            sc[2] = math.sqrt(th[1] * th[3])
        if self.friction:
            m_diag = np.diag(self.mass_matrix(np.zeros(self.n), th))
            sc[self.n_inertial:] = np.maximum(sc[self.n_inertial:], m_diag)
        return sc

    def project(self, theta: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Clip theta into the set of parameters some real arm of the family has.

        one-link: m' > 0; two-link: m1 + m2' > m2' > 0 (m1 > 0); three-link:
        m1 + mu > mu > 0 and I mu > s^2 (link 3's inertia about its own centre
        of mass is positive: I - s^2/mu3 > 0 for some mu3 <= mu); viscous
        coefficients >= 0. The set is convex and M(q) is positive definite on
        it for every q. Margins of 1e-6 relative keep the inequalities strict.

        With ``margin`` in (0, 1) the set shrinks (convex still) to where the
        masses m1, m2' (or mu) lie between margin and 1 / margin times the
        model's own, link 3's inertia I is at most 1 / margin times and its
        centroidal inertia I - s^2/mu at least margin times the model's (so
        |s| <= the model's sqrt(mu I) / margin). There M = J^T B J -- J of full
        rank at every q, B holding m1 and body 3's mass-inertia block with
        smallest eigenvalue >= mu (I - s^2/mu) / (mu + I) -- is uniformly
        positive definite with a bounded inverse, instead of singular on the
        boundary I mu = s^2. Entries outside are clipped; an s too large for
        the clipped I is shrunk onto the bound.
        """
        th = np.array(theta, dtype=float)
        ref = self.theta()
        tiny = 1e-6 * np.abs(ref[: self.n_inertial]).max()
        hi = 1.0 / margin if margin > 0 else math.inf
        if self._kind == "one":
            th[0] = min(max(th[0], margin * ref[0], tiny), hi * ref[0])
        else:
            th[1] = min(max(th[1], margin * ref[1], tiny), hi * ref[1])             # m2' (two-link) or mu > 0
            m1 = ref[0] - ref[1]
            th[0] = min(max(th[0], th[1] * (1 + 1e-6) + max(margin * m1, tiny)), th[1] + hi * m1)     # m1 > 0
        if self._kind == "three":
            floor = max(margin * (ref[3] - ref[2] ** 2 / ref[1]), 1e-6 * tiny)     # link 3's centroidal inertia
            th[3] = min(max(th[3], th[2] ** 2 / th[1] * (1 + 1e-6) + floor), hi * ref[3])
            if th[3] < th[2] ** 2 / th[1] * (1 + 1e-6) + floor:                      # I at its ceiling: shrink s
                th[2] = math.copysign(math.sqrt((th[3] - floor) * th[1] / (1 + 1e-6)), th[2])
        if self.friction:
            th[self.n_inertial:] = np.maximum(th[self.n_inertial:], 0.0)
        return th

    def mass_matrix(self, q: Any, theta: Any) -> np.ndarray:
        """M(q) = sum_p theta_p M_p(q) for a parameter vector (e.g. an adaptive estimate)."""
        q = as_vector(q, self.n, "q")
        th = as_vector(theta, self.n_params, "theta")
        return np.einsum("p,pij->ij", th[: self.n_inertial], self.basis(q)[0])


class ScalingRegressor(Regressor):
    """theta = [theta_M, theta_C, theta_G(, theta_F)] scaling a model's own terms (see the module docstring)."""

    def __init__(self, model: Model, friction: bool = False):
        self.model = model
        self.n = model.n
        self.friction = bool(friction)
        self.param_names = ("scale_M", "scale_C", "scale_G") + (("scale_F",) if self.friction else ())
        self.n_params = len(self.param_names)
        self.n_inertial = 3

    def theta(self, model: Model | None = None) -> np.ndarray:
        """All ones for the model itself; another model has no scaling parameters in this form."""
        if model is not None and model is not self.model:
            raise InputError("theta: the scaling parametrisation is relative to its own model; it has no "
                             f"parameters for another {type(model).__name__}")
        return np.ones(self.n_params)

    def _cv(self, q: np.ndarray, qd: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, qd) v by polarisation of the quadratic V."""
        vt = self.model.velocity_terms
        return 0.5 * (vt(q, qd + v) - vt(q, qd) - vt(q, v))

    def filtered(self, q: Any, qd: Any, qr_d: Any, qr_dd: Any) -> np.ndarray:
        n, m = self.n, self.model
        q, qd = as_vector(q, n, "q"), as_vector(qd, n, "qd")
        qr_d, qr_dd = as_vector(qr_d, n, "qr_d"), as_vector(qr_dd, n, "qr_dd")
        cols = [m.mass_matrix(q, qd) @ qr_dd, self._cv(q, qd, qr_d), m.gravity(q)]
        if self.friction:
            cols.append(m.smooth_friction(q, qr_d))
        return np.column_stack(cols)

    def project(self, theta: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Keep the inertia scale positive (>= 1e-6; in [margin, 1 / margin] for a margin) and the friction
        scale >= 0."""
        th = np.array(theta, dtype=float)
        th[0] = min(max(th[0], margin, 1e-6), 1.0 / margin if margin > 0 else math.inf)
        if self.friction:
            th[3] = max(th[3], 0.0)
        return th

    def mass_matrix(self, q: Any, theta: Any) -> np.ndarray:
        q = as_vector(q, self.n, "q")
        return as_vector(theta, self.n_params, "theta")[0] * self.model.mass_matrix(q)

    def coriolis_matrix(self, q: Any, qd: Any, theta: Any = None) -> np.ndarray:
        q, qd = as_vector(q, self.n, "q"), as_vector(qd, self.n, "qd")
        th = self.theta() if theta is None else as_vector(theta, self.n_params, "theta")
        return th[1] * np.column_stack([self._cv(q, qd, e) for e in np.eye(self.n)])


def regressor_for(model: Model, friction: bool = False) -> Regressor:
    """The closed-form regressor of the one-, two- and three-link arms (see :class:`ArmRegressor`),
    else the scaling parametrisation of ``model`` (:class:`ScalingRegressor`)."""
    if isinstance(model, (OneLinkArm, TwoLinkArm, ThreeLinkArm)):
        return ArmRegressor(model, friction)
    return ScalingRegressor(model, friction)


def theta_from_model(model: Model, friction: bool = False) -> np.ndarray:
    """The lumped parameters theta of a one-, two- or three-link arm (see the module docstring)."""
    return ArmRegressor(model, friction).theta()


def coriolis_matrix(model: Model, q: Any, qd: Any) -> np.ndarray:
    """The Christoffel-symbol C(q, qd) of ``model`` (V = C qd, Mdot - 2C skew-symmetric for a Lagrangian V)."""
    return regressor_for(model).coriolis_matrix(q, qd)
