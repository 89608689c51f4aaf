"""Quasi-static closed-loop poles over the workspace (eq. 10.19), robust and scheduled gains.

Near a configuration q, and for slow motion, a servo with fixed gains that
are *not* multiplied by M(q) -- plain PD, or the feedforward scheme of
Fig. 10.6 -- leaves the error equation

    Edd + M^-1(q) Kv Ed + M^-1(q) Kp E = 0                        (eq. 10.19)

whose poles are the eigenvalues of A(q) = [[0, I], [-M^-1 Kp, -M^-1 Kv]]:
they move as the arm moves. Computed torque puts M in front of the servo
law, so its poles are those of Edd + Kv Ed + Kp E = 0 (eq. 10.18), the same
everywhere. Between the two lie the two remedies the book mentions after
eq. 10.19: a robust choice of constant gains whose poles stay in a band over
the workspace, and gains scheduled with the configuration, Kp(q) = M(q) kp0,
Kv(q) = M(q) kv0, which pin the quasi-static poles.

Damping is reported two ways. Each pole lambda has zeta = -Re(lambda)/|lambda|
(1 for a real pole, however overdamped). The modal view solves
Kp phi = omega^2 M phi (modes Phi with Phi^T M Phi = I) and reads
zeta_i = D_ii / (2 omega_i) off D = Phi^T Kv Phi; it is exact when D is
diagonal (``modal_coupling`` = 0), e.g. when Kv is proportional to Kp, and
then also exceeds 1 for an overdamped mode.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, Literal, Sequence

import numpy as np
from scipy.linalg import eigh
from scipy.optimize import minimize

from app.arms.base import InputError, Model, as_vector

__all__ = ["Law", "PoleReport", "PoleMap", "RobustDesign", "gain_matrix", "closed_loop_matrix",
           "quasi_static_poles", "pole_map", "configuration_grid", "robust_fixed_gains", "nominal_gains",
           "scheduled_gains"]

#: "fixed": torque gains acting on the arm directly (PD, feedforward; eq. 10.19);
#: "computed_torque": unit-mass gains behind alpha = M (eq. 10.18);
#: "scheduled": unit-mass gains kp0, kv0 turned into torque gains M(q) kp0, M(q) kv0.
Law = Literal["fixed", "pd", "feedforward", "computed_torque", "scheduled"]


def gain_matrix(k: Any, n: int, name: str) -> np.ndarray:
    """A gain given as a number, a diagonal (length n) or an n x n matrix, as a matrix."""
    a = np.asarray(k, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.ndim == 1:
        a = np.diag(as_vector(a, n, name))
    if a.shape != (n, n) or not np.all(np.isfinite(a)):
        raise InputError(f"{name} must be a number, {n} diagonal entries or an {n}x{n} matrix, got shape {a.shape}")
    return a


def _stiffness_damping(model: Model, q: np.ndarray, kp: Any, kv: Any,
                       law: str) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """K and D of Edd + D Ed + K E = 0 for the law at q, and the (Kp, Kv, M) triple of its modal view."""
    n = model.n
    kp_m, kv_m = gain_matrix(kp, n, "kp"), gain_matrix(kv, n, "kv")
    eye = np.eye(n)
    if law in ("fixed", "pd", "feedforward"):
        m = model.mass_matrix(q)
        return np.linalg.solve(m, kp_m), np.linalg.solve(m, kv_m), (kp_m, kv_m, m)
    if law == "computed_torque":
        return kp_m, kv_m, (kp_m, kv_m, eye)
    if law == "scheduled":
        # Literally M^-1 (M kp0): equal to kp0 up to rounding, which is the point being shown.
        m = model.mass_matrix(q)
        return np.linalg.solve(m, m @ kp_m), np.linalg.solve(m, m @ kv_m), (kp_m, kv_m, eye)
    raise InputError(f"law must be one of 'fixed', 'pd', 'feedforward', 'computed_torque', 'scheduled', got {law!r}")


def _modal(kp: np.ndarray, kv: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Modal frequencies, damping ratios and coupling of M Edd + Kv Ed + Kp E = 0.

    For symmetric Kp the generalised symmetric eigenproblem Kp phi = w^2 M phi
    gives M-orthonormal modes Phi (robust for repeated frequencies); then
    D = Phi^T Kv Phi and zeta_i = D_ii / (2 w_i). A non-symmetric Kp falls
    back to the eigenvectors of M^-1 Kp.
    """
    n = m.shape[0]
    if np.allclose(kp, kp.T, rtol=1e-12, atol=0) and np.allclose(m, m.T, rtol=1e-12, atol=0):
        w2, phi = eigh(0.5 * (kp + kp.T), 0.5 * (m + m.T))
        dm = phi.T @ kv @ phi
    else:
        w2, phi = np.linalg.eig(np.linalg.solve(m, kp))
        order = np.argsort(w2.real)
        w2, phi = w2.real[order], phi[:, order].real
        dm = np.linalg.lstsq(phi, np.linalg.solve(m, kv) @ phi, rcond=None)[0]
    wn = np.sqrt(np.maximum(w2, 0.0))
    zeta = np.diag(dm) / (2.0 * np.where(wn > 0, wn, np.inf))
    off = dm - np.diag(np.diag(dm))
    coupling = float(np.max(np.abs(off)) / max(float(np.max(np.abs(np.diag(dm)))), 1e-300)) if n > 1 else 0.0
    return wn, zeta, coupling


def closed_loop_matrix(model: Model, q: Any, kp: Any, kv: Any, law: Law = "fixed") -> np.ndarray:
    """A(q) = [[0, I], [-K, -D]] of the quasi-static error equation at q (eqs. 10.18, 10.19)."""
    q = as_vector(q, model.n, "q")
    k, d, _ = _stiffness_damping(model, q, kp, kv, law)
    n = model.n
    return np.block([[np.zeros((n, n)), np.eye(n)], [-k, -d]])


@dataclass
class PoleReport:
    """Quasi-static poles at one configuration (see the module docstring for the two dampings)."""

    q: np.ndarray
    poles: np.ndarray
    damping: np.ndarray
    natural_frequency: np.ndarray
    modal_frequency: np.ndarray
    modal_damping: np.ndarray
    modal_coupling: float

    def to_dict(self) -> dict[str, Any]:
        return {"q": self.q.tolist(), "poles_re": self.poles.real.tolist(), "poles_im": self.poles.imag.tolist(),
                "damping": self.damping.tolist(), "natural_frequency": self.natural_frequency.tolist(),
                "modal_frequency": self.modal_frequency.tolist(), "modal_damping": self.modal_damping.tolist(),
                "modal_coupling": self.modal_coupling}


def quasi_static_poles(model: Model, q: Any, kp: Any, kv: Any, law: Law = "fixed") -> PoleReport:
    """Closed-loop poles, damping ratios and natural frequencies at configuration q.

    Parameters
    ----------
    model
        The arm (its M(q) is used; for ``"computed_torque"`` only its size).
    q
        Configuration.
    kp, kv
        Gains: number, diagonal or matrix; torque gains [N m/rad, N m s/rad]
        for ``"fixed"``, unit-mass gains [1/s^2, 1/s] for the other laws.
    law
        See :data:`Law`.
    """
    q = as_vector(q, model.n, "q")
    k, d, modal = _stiffness_damping(model, q, kp, kv, law)
    n = model.n
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-k, -d]])
    poles = np.linalg.eigvals(a)
    poles = poles[np.lexsort((poles.imag, poles.real))]
    mag = np.abs(poles)
    damping = np.where(mag > 0, -poles.real / np.where(mag > 0, mag, 1.0), 1.0)
    wn, zeta, coupling = _modal(*modal)
    return PoleReport(q, poles, damping, mag, wn, zeta, coupling)


@dataclass
class PoleMap:
    """Quasi-static poles over a set of configurations, one row per configuration."""

    configurations: np.ndarray
    poles: np.ndarray
    damping: np.ndarray
    natural_frequency: np.ndarray
    modal_frequency: np.ndarray
    modal_damping: np.ndarray

    @property
    def damping_range(self) -> tuple[float, float]:
        """Smallest and largest per-pole damping ratio over the map."""
        return float(self.damping.min()), float(self.damping.max())

    @property
    def modal_damping_range(self) -> tuple[float, float]:
        return float(self.modal_damping.min()), float(self.modal_damping.max())


def pole_map(model: Model, configurations: Any, kp: Any, kv: Any, law: Law = "fixed") -> PoleMap:
    """:func:`quasi_static_poles` at each configuration (rows of ``configurations``)."""
    qs = np.atleast_2d(np.asarray(configurations, dtype=float))
    reps = [quasi_static_poles(model, q, kp, kv, law) for q in qs]
    return PoleMap(qs, np.array([r.poles for r in reps]), np.array([r.damping for r in reps]),
                   np.array([r.natural_frequency for r in reps]), np.array([r.modal_frequency for r in reps]),
                   np.array([r.modal_damping for r in reps]))


def configuration_grid(model: Model, points: int = 7, ranges: Sequence[tuple[float, float]] | None = None,
                       joints: Sequence[int] | None = None) -> np.ndarray:
    """A grid of configurations: ``points`` values per varied joint over its range.

    Parameters
    ----------
    ranges
        (low, high) per joint; default (-pi, pi) for every joint.
    joints
        Joints to vary (the others stay at the middle of their range); default
        all. For the planar arms M(q) does not depend on theta1, so varying
        joints 2..n suffices.
    """
    n = model.n
    if points < 1:
        raise InputError(f"points must be >= 1, got {points}")
    ranges = [(-np.pi, np.pi)] * n if ranges is None else list(ranges)
    if len(ranges) != n:
        raise InputError(f"ranges must give (low, high) for each of the {n} joints, got {len(ranges)}")
    joints = list(range(n)) if joints is None else list(joints)
    axes = [np.linspace(lo, hi, points) if j in joints else np.array([0.5 * (lo + hi)])
            for j, (lo, hi) in enumerate(ranges)]
    return np.array(list(itertools.product(*axes)), dtype=float)


@dataclass
class RobustDesign:
    """Constant torque gains with proportional damping Kv = c Kp (see :func:`robust_fixed_gains`)."""

    kp: np.ndarray
    kv: np.ndarray
    frequency_range: tuple[float, float]
    damping_range: tuple[float, float]

    @property
    def worst_deviation(self) -> float:
        """max |zeta - 1| over the modes and the configurations."""
        return float(max(1.0 - self.damping_range[0], self.damping_range[1] - 1.0))


def _modal_frequencies(model: Model, qs: np.ndarray, kp: np.ndarray) -> np.ndarray:
    # eigenvalues of M^-1 Kp = those of the symmetric Kp^1/2 M^-1 Kp^1/2
    s = np.sqrt(kp)
    return np.sqrt(np.concatenate([np.linalg.eigvalsh(s[:, None] * np.linalg.inv(model.mass_matrix(q)) * s[None, :])
                                   for q in qs]))


def _proportional_design(model: Model, qs: np.ndarray, kp: np.ndarray, wn_min: float) -> RobustDesign:
    w = _modal_frequencies(model, qs, kp)
    alpha = (wn_min / w.min()) ** 2            # scales every omega by sqrt(alpha)
    kp = alpha * kp
    lo, hi = wn_min, float(w.max()) * np.sqrt(alpha)
    c = 4.0 / (lo + hi)                         # zeta_i = c omega_i / 2: symmetric about 1 at lo and hi
    return RobustDesign(kp, c * kp, (lo, hi), (c * lo / 2.0, c * hi / 2.0))


def robust_fixed_gains(model: Model, configurations: Any, wn_min: float) -> RobustDesign:
    """Constant diagonal gains keeping the quasi-static damping near 1 over the configurations.

    With damping proportional to stiffness, Kv = c Kp, every mode of
    eq. 10.19 decouples exactly: its frequency omega_i(q) is a square root of
    an eigenvalue of M^-1(q) Kp and its damping ratio is zeta_i = c omega_i / 2.
    Over the configurations the frequencies span [omega_lo, omega_hi]; the
    c that minimises the worst |zeta - 1| centres the band,
    c = 4 / (omega_lo + omega_hi), leaving a worst deviation
    (rho - 1) / (rho + 1) with rho = omega_hi / omega_lo. The diagonal of Kp
    is then chosen (Nelder-Mead over its ratios) to make rho as small as
    possible, and scaled so that the slowest mode has omega_lo = ``wn_min``.

    Parameters
    ----------
    configurations
        Rows of q over which the poles must stay in the band.
    wn_min
        Required lowest natural frequency [rad/s] (the closed-loop stiffness).
    """
    qs = np.atleast_2d(np.asarray(configurations, dtype=float))
    if not (np.isfinite(wn_min) and wn_min > 0):
        raise InputError(f"wn_min must be a finite positive frequency in rad/s, got {wn_min}")
    n = model.n
    start = np.log(np.array([model.mass_matrix(q).diagonal() for q in qs]).mean(axis=0))

    def spread(z: np.ndarray) -> float:
        w = _modal_frequencies(model, qs, np.exp(np.concatenate([[start[0]], z])))
        return float(np.log(w.max() / w.min()))

    if n > 1:
        res = minimize(spread, start[1:], method="Nelder-Mead", options={"xatol": 1e-6, "fatol": 1e-9})
        logk = np.concatenate([[start[0]], res.x])
    else:
        logk = start
    return _proportional_design(model, qs, np.exp(logk), wn_min)


def nominal_gains(model: Model, q0: Any, wn: float) -> tuple[np.ndarray, np.ndarray]:
    """The naive fixed design: critically damped at one configuration, diagonal of M(q0) only.

    kp_i = wn^2 M_ii(q0), kv_i = 2 wn M_ii(q0) -- what one gets by tuning each
    joint as if it were alone, at a single pose.
    """
    m = model.mass_matrix(as_vector(q0, model.n, "q0")).diagonal()
    return wn * wn * m, 2.0 * wn * m


def scheduled_gains(model: Model, q: Any, kp0: Any, kv0: Any) -> tuple[np.ndarray, np.ndarray]:
    """Configuration-scheduled torque gains Kp(q) = M(q) kp0, Kv(q) = M(q) kv0.

    Precomputed along a path (like the torque table of Fig. 10.6) they keep
    the quasi-static poles of eq. 10.19 where the unit-mass gains kp0, kv0
    put them: M^-1 Kp(q) = kp0 at every q.
    """
    q = as_vector(q, model.n, "q")
    m = model.mass_matrix(q)
    n = model.n
    return m @ gain_matrix(kp0, n, "kp0"), m @ gain_matrix(kv0, n, "kv0")
