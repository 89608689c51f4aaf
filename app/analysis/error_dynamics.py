"""The ideal closed-loop error of the partitioned laws (eqs. 10.17-10.18).

With a perfect model, computed torque leaves the servo error obeying the
linear, decoupled equation ``edd_i + kv_i ed_i + kp_i e_i = 0`` on every joint
(eq. 10.18, the joint-by-joint form of eq. 10.17). This module solves it in
closed form from an initial error, so a plot can lay the ideal response over
a simulated one: the gap between them is what model error, sampling, delay,
noise and disturbances cost.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.arms.base import InputError

__all__ = ["ideal_error_response", "damping_regime"]


def damping_regime(kp: float, kv: float, rtol: float = 1e-9) -> str:
    """``"underdamped"``, ``"critically_damped"`` or ``"overdamped"`` for edd + kv ed + kp e = 0.

    Critical damping is kv = 2 sqrt(kp) (eq. 10.18 with k_CL = kp); ``rtol`` is the
    relative tolerance on the discriminant kv^2 - 4 kp.
    """
    disc = kv * kv - 4.0 * kp
    if abs(disc) <= rtol * max(kv * kv, 4.0 * kp):
        return "critically_damped"
    return "overdamped" if disc > 0 else "underdamped"


def _vec(x: Any, n: int | None, name: str) -> np.ndarray:
    v = np.atleast_1d(np.asarray(x, dtype=float))
    if v.ndim != 1 or (n is not None and v.size not in (1, n)):
        raise InputError(f"{name} must be a number or a vector of length {n}, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be finite, got {v.tolist()}")
    return v


def ideal_error_response(t: Any, e0: Any, ed0: Any, kp: Any, kv: Any) -> tuple[np.ndarray, np.ndarray]:
    """Solve edd + kv ed + kp e = 0 per joint from e(0) = e0, ed(0) = ed0 (eq. 10.18).

    Writing a = kv / 2 and d = kp - a^2, every regime has the one form

        e(t) = exp(-a t) [e0 C(t) + (ed0 + a e0) S(t)]

    with C = cos(w t), S = sin(w t) / w, w = sqrt(d) when underdamped (d > 0);
    C = 1, S = t when critically damped (d = 0); and C = cosh(b t),
    S = sinh(b t) / b, b = sqrt(-d) when overdamped. S is continuous in d, so
    the formula has no cancellation near critical damping; the overdamped
    products are evaluated as exponentials of (b - a) t and with expm1 so they
    neither overflow nor lose precision for small b.

    Parameters
    ----------
    t
        Times [s] from the start of the response, shape (N,).
    e0, ed0
        Initial error and error rate per joint, shape (n,).
    kp, kv
        Diagonals of K_p (> 0) and K_v (>= 0), numbers or shape (n,).

    Returns
    -------
    e, ed
        Error and its rate, shape (N, n).

    Raises
    ------
    InputError
        On non-finite input, mismatched lengths, kp <= 0 or kv < 0.
    """
    t = _vec(t, None, "t")
    e0 = _vec(e0, None, "e0")
    n = e0.size
    ed0 = np.broadcast_to(_vec(ed0, n, "ed0"), (n,))
    kp = np.broadcast_to(_vec(kp, n, "kp"), (n,))
    kv = np.broadcast_to(_vec(kv, n, "kv"), (n,))
    if np.any(kp <= 0):
        raise InputError(f"kp must be > 0 on every joint, got {kp.tolist()}")
    if np.any(kv < 0):
        raise InputError(f"kv must be >= 0 on every joint, got {kv.tolist()}")

    tt = t[:, None]
    a = 0.5 * kv
    d = kp - a * a
    under = d > 0
    w = np.sqrt(np.where(under, d, 0.0))
    b = np.sqrt(np.where(under, 0.0, -d))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        # Underdamped (and critical as the limit w -> 0 of sin(w t) / w = t).
        decay = np.exp(-a * tt)
        wt = w * tt
        s_under = np.where(w > 0, np.sin(wt) / np.where(w > 0, w, 1.0), tt)
        c_under = np.cos(wt)
        # Overdamped: exp(-a t) cosh(b t) and exp(-a t) sinh(b t) / b without overflow.
        grow = np.exp((b - a) * tt)
        fast = np.exp(-(a + b) * tt)
        c_over = 0.5 * (grow + fast)
        s_over = np.where(b > 0, grow * (-np.expm1(-2.0 * b * tt)) / (2.0 * np.where(b > 0, b, 1.0)),
                          decay * tt)
    ec = np.where(under, decay * c_under, c_over)  # exp(-a t) C(t)
    es = np.where(under, decay * s_under, s_over)  # exp(-a t) S(t)
    k = ed0 + a * e0
    e = e0 * ec + k * es
    # d/dt [exp(-a t) C] = -a ec - d es and d/dt [exp(-a t) S] = ec - a es (C' = -d S, S' = C).
    ed = e0 * (-a * ec - d * es) + k * (ec - a * es)
    return e, ed
