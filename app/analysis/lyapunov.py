"""Lyapunov's direct method (Section 10.7): candidate functions, their rate along runs, and a checker.

A state is x = (q, qd) stacked (length 2n) for the mechanical systems; the
checker :func:`check_lyapunov` itself only needs a candidate v(x) and the
closed-loop vector field f(x) of eq. 10.35, so it applies to any autonomous
system xdot = f(x) (the autograder uses it for Exercises 10.11-10.16).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Optional

import numpy as np
from scipy.integrate import quad, solve_ivp
from scipy.optimize import least_squares, minimize

from app.control.base import Controller
from app.arms.base import Arm, DynamicsError, InputError, Model, as_vector

__all__ = ["REGULATOR_LYAPUNOV", "regulator_energy", "regulator_energy_rate", "rest_energy",
           "pd_gravity_lyapunov", "pd_gravity_vdot",
           "Candidate", "VectorField", "gradient", "closed_loop_field",
           "block_energy", "quadratic_candidate", "nonlinear_spring_candidate", "pd_gravity_candidate",
           "pd_energy_candidate", "transpose_jacobian_candidate",
           "RunLyapunov", "lyapunov_along_run",
           "CheckOutcome", "LyapunovReport", "check_lyapunov"]


def pd_gravity_lyapunov(model: Model, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, kp: np.ndarray) -> np.ndarray:
    """v = 1/2 qd^T M(q) qd + 1/2 E^T Kp E (eq. 10.47) at each row of q, qd.

    Parameters
    ----------
    q, qd
        Arrays of shape (N, n) (a run's true state).
    q_d
        The set point, shape (n,) or (N, n).
    kp
        Diagonal of Kp, shape (n,).
    """
    q, qd = np.atleast_2d(q), np.atleast_2d(qd)
    e = np.broadcast_to(q_d, q.shape) - q
    kin = np.array([qdk @ model.mass_matrix(qk) @ qdk for qk, qdk in zip(q, qd)])
    return 0.5 * kin + 0.5 * np.sum(kp * e * e, axis=1)


def pd_gravity_vdot(qd: np.ndarray, kd: np.ndarray) -> np.ndarray:
    """vdot = -qd^T Kd qd (eq. 10.48), using the identity of eq. 10.49."""
    qd = np.atleast_2d(qd)
    return -np.sum(kd * qd * qd, axis=1)


#: Registered regulators with a known Lyapunov function: name -> whether v adds the potential energy.
#: v of eq. 10.47 (the energy of the arm and of the spring Kp) for Example 10.6's law and the laws of
#: Exercises 10.11 and 10.12; with the potential energy for Exercise 10.15's law without a gravity model.
#: (The laws of Exercises 10.13 and 10.14 have none here: finding theirs is what those exercises ask.)
REGULATOR_LYAPUNOV: dict[str, bool] = {"pd_gravity": False, "exercise_10_11": False, "exercise_10_12": False,
                                       "exercise_10_15": True}


def regulator_energy(model: Model, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, kp: np.ndarray, *,
                     rest: Optional[float] = None) -> np.ndarray:
    """v = 1/2 qd^T M(q) qd + 1/2 E^T Kp E (eq. 10.47), at each row; with ``rest``, plus P(q) - ``rest``.

    The energy of the arm and of a spring Kp pulling it to the set point: the Lyapunov function of Example
    10.6 and of the regulators of Exercises 10.11 and 10.12. A law without a gravity model (Exercise 10.15)
    lets gravity do work, so its function adds the potential energy P (G = dP/dq), less its value at the rest
    point, ``rest`` = :func:`rest_energy`, which is then the minimum, v = 0, not E = 0.
    """
    v = pd_gravity_lyapunov(model, q, qd, q_d, kp)
    if rest is not None:
        v = v + np.array([model.potential_energy(qk) for qk in np.atleast_2d(q)]) - rest
    return v


def rest_energy(model: Model, q_d: np.ndarray, kp: np.ndarray) -> float:
    """P(q*) + 1/2 (q_d - q*)^T Kp (q_d - q*) at the rest point q* of a law without a gravity model.

    q* minimises the potential of gravity and the spring Kp (where Kp (q_d - q*) = G(q*), Exercise 10.15),
    found from q_d; subtracting this value makes v of :func:`regulator_energy` zero at rest, positive
    elsewhere, as a Lyapunov function of that equilibrium is.
    """
    q_d = np.asarray(q_d, dtype=float)

    def u(q: np.ndarray) -> float:
        return model.potential_energy(q) + 0.5 * float(np.sum(kp * (q_d - q) ** 2))

    best = minimize(u, q_d, jac=lambda q: model.gravity(q) - kp * (q_d - q), method="BFGS", options={"gtol": 1e-10})
    return float(min(best.fun, u(q_d)))


def regulator_energy_rate(model: Model, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, tau: np.ndarray,
                          kp: np.ndarray, *, potential: bool = False) -> np.ndarray:
    """d/dt of :func:`regulator_energy` along a run, from the torques the law applied.

    With eq. 10.49, qd^T (M qdd + 1/2 Mdot qd) = qd^T (tau - G - F) for any law, so
    vdot = qd^T (tau - G(q) - F(q, qd) - Kp E) (set point held), and without the - G with ``potential``
    (P's rate is qd^T G). For the law of Example 10.6 this is eq. 10.48 minus the friction's work.
    """
    q, qd, tau = np.atleast_2d(q), np.atleast_2d(qd), np.atleast_2d(tau)
    e = np.broadcast_to(q_d, q.shape) - q
    out = np.empty(len(q))
    for k, (qk, qdk, tk, ek) in enumerate(zip(q, qd, tau, e)):
        rest = tk - model.friction(qk, qdk) - kp * ek
        if not potential:
            rest = rest - model.gravity(qk)
        out[k] = float(qdk @ rest)
    return out


# -- general tools ---------------------------------------------------------------------

_BIG = 1e300  # "infeasible" for the minimisers (a finite value: inf - inf would be NaN)

#: A candidate Lyapunov function v(x) -> float.
Candidate = Callable[[np.ndarray], float]
#: An autonomous vector field f(x) -> xdot (eq. 10.35).
VectorField = Callable[[np.ndarray], np.ndarray]


def gradient(v: Candidate, x: Any, method: str = "central") -> np.ndarray:
    """grad v at x, by central differences or by the complex step.

    ``"central"``: (v(x + h e_i) - v(x - h e_i)) / 2h with h = eps^(1/3) max(1, |x_i|),
    whose truncation and round-off errors are both ~1e-11 relative for
    smooth v. ``"complex"``: Im v(x + i h e_i) / h with h = 1e-30, exact to
    rounding, but only for a v written with functions that accept complex
    numbers (numpy, not ``math``; the models' terms use ``math``).
    """
    x = np.asarray(x, dtype=float)
    g = np.empty(x.size)
    if method == "complex":
        h = 1e-30
        for i in range(x.size):
            xc = x.astype(complex)
            xc[i] += 1j * h
            g[i] = np.imag(v(xc)) / h
        return g
    if method != "central":
        raise InputError(f"gradient method must be 'central' or 'complex', got {method!r}")
    for i in range(x.size):
        h = 6.0e-6 * max(1.0, abs(x[i]))
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        g[i] = (float(v(xp)) - float(v(xm))) / (xp[i] - xm[i])
    return g


def closed_loop_field(plant: Any, controller: Controller, q_d: Any, qd_d: Any = None, qdd_d: Any = None,
                      t: float = 0.0) -> VectorField:
    """The continuous-time closed loop x = (q, qd), xdot = (qd, qdd) of a plant under a law.

    qdd = forward_dynamics(q, qd, controller(t, q, qd, q_d, qd_d, qdd_d)) (eq. 10.12).
    The law is evaluated afresh at every x with the desired values held
    (a set point: qd_d = qdd_d = 0 by default), i.e. as a memoryless
    continuous-time law without sampling: fine for the regulators of
    Section 10.7 and the Cartesian laws, not for laws with internal state
    (integrators, held models). The plant's friction is its smooth part plus
    c sgn(qd).
    """
    n = plant.n
    q_d = as_vector(q_d, n, "q_d")
    qd_d = np.zeros(n) if qd_d is None else as_vector(qd_d, n, "qd_d")
    qdd_d = np.zeros(n) if qdd_d is None else as_vector(qdd_d, n, "qdd_d")

    def f(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        q, qd = x[:n], x[n:]
        tau = controller.compute(t, q.copy(), qd.copy(), q_d, qd_d, qdd_d)
        return np.concatenate([qd, plant.forward_dynamics(q, qd, tau)])

    return f


# -- the standard candidates -------------------------------------------------------------

def block_energy(m: float, k: float) -> Candidate:
    """v = 1/2 m xd^2 + 1/2 k x^2, the energy of the mass-spring block (eq. 10.30); x = (x, xd)."""
    return lambda x: 0.5 * m * x[1] * x[1] + 0.5 * k * x[0] * x[0]


def quadratic_candidate(p: Any = None) -> Candidate:
    """v = 1/2 X^T P X (eq. 10.37 with P = I, the default)."""
    if p is None:
        return lambda x: 0.5 * (np.asarray(x) @ np.asarray(x))
    p = np.asarray(p, dtype=float)
    return lambda x: 0.5 * (np.asarray(x) @ p @ np.asarray(x))


def nonlinear_spring_candidate(k: Callable[[float], float],
                               potential: Optional[Callable[[float], float]] = None) -> Candidate:
    """v = 1/2 xd^2 + integral_0^x k(lambda) d lambda (eq. 10.41); x = (x, xd).

    ``potential`` is the integral in closed form; if omitted it is computed
    by adaptive quadrature (to ~1e-12, so central-difference gradients stay accurate).
    """
    if potential is None:
        def potential(x: float) -> float:
            return quad(k, 0.0, x, epsabs=1e-13, epsrel=1e-12)[0]
    return lambda x: 0.5 * x[1] * x[1] + potential(float(x[0]))


def _split(model: Any, x: Any) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=float)
    n = model.n
    if x.shape != (2 * n,):
        raise InputError(f"the state x = (q, qd) must have length {2 * n}, got shape {x.shape}")
    return x[:n], x[n:]


def pd_gravity_candidate(model: Any, q_d: Any, kp: Any) -> Candidate:
    """v = 1/2 qd^T M(q) qd + 1/2 E^T Kp E (eq. 10.47), E = q_d - q; x = (q, qd)."""
    q_d = as_vector(q_d, model.n, "q_d")
    kp = np.broadcast_to(np.asarray(kp, dtype=float), (model.n,))

    def v(x: np.ndarray) -> float:
        q, qd = _split(model, x)
        e = q_d - q
        return 0.5 * float(qd @ model.mass_matrix(q) @ qd) + 0.5 * float(np.sum(kp * e * e))

    return v


def pd_energy_candidate(model: Any, q_d: Any, kp: Any, q_ref: Any = None) -> Candidate:
    """v = 1/2 qd^T M qd + 1/2 E^T Kp E + P(q) - c: the closed loop's energy under tau = Kp E - Kv qd.

    For the regulator without gravity compensation (Exercise 10.15) this is
    the natural candidate: its rate is -qd^T Kv qd. The constant c makes
    v(q_ref, 0) = 0 (q_ref defaults to the set point q_d; give the true rest
    point to study stability about it).
    """
    q_d = as_vector(q_d, model.n, "q_d")
    kp = np.broadcast_to(np.asarray(kp, dtype=float), (model.n,))
    q_ref = q_d if q_ref is None else as_vector(q_ref, model.n, "q_ref")
    e_ref = q_d - q_ref
    c = 0.5 * float(np.sum(kp * e_ref * e_ref)) + model.potential_energy(q_ref)

    def v(x: np.ndarray) -> float:
        q, qd = _split(model, x)
        e = q_d - q
        return (0.5 * float(qd @ model.mass_matrix(q) @ qd) + 0.5 * float(np.sum(kp * e * e))
                + model.potential_energy(q) - c)

    return v


def transpose_jacobian_candidate(model: Arm, chi_d: Any, kp: Any) -> Candidate:
    """v = 1/2 qd^T M(q) qd + 1/2 e_x^T Kp e_x, e_x = chi_d - chi(q) (Exercise 10.16).

    With tau = J^T (Kp e_x - Kv J qd) + G its rate is -(J qd)^T Kv (J qd):
    the Cartesian error acts as a spring pulling the tool.
    """
    chi_d = as_vector(chi_d, model.task_dim, "chi_d")
    kp = np.broadcast_to(np.asarray(kp, dtype=float), (model.task_dim,))

    def v(x: np.ndarray) -> float:
        q, qd = _split(model, x)
        e = chi_d - model.tool_pose(q)
        return 0.5 * float(qd @ model.mass_matrix(q) @ qd) + 0.5 * float(np.sum(kp * e * e))

    return v


# -- along a run ---------------------------------------------------------------------------

@dataclass
class RunLyapunov:
    """v and its rate along a run, sampled at the servo ticks.

    ``vdot_state`` differentiates the recorded v in time (central
    differences, one-sided at the ends); ``vdot_model`` is grad v . f(x) at
    each recorded state, f being the recorded (qd, qdd) unless a vector
    field was given. Their difference measures the sampling effect and the
    differencing error; ``max_increase`` is the largest tick-to-tick rise of v.
    """

    t: np.ndarray
    v: np.ndarray
    vdot_state: np.ndarray
    vdot_model: np.ndarray

    @property
    def max_increase(self) -> float:
        return float(np.max(np.diff(self.v))) if self.v.size > 1 else 0.0


def lyapunov_along_run(v: Candidate, result: Any, f: Optional[VectorField] = None,
                       method: str = "central") -> RunLyapunov:
    """Evaluate a candidate v(x) and vdot along a simulated run (a :class:`app.sim.simulator.SimResult`).

    Parameters
    ----------
    v
        Candidate of the state x = (q, qd).
    result
        The run (its true, recorded states are used).
    f
        Optional closed-loop vector field for vdot = grad v . f(x); by default
        the run's own recorded derivative (qd, qdd) is used.
    method
        Gradient method, see :func:`gradient`.
    """
    x = np.hstack([result.q, result.qd])
    vals = np.array([float(v(xk)) for xk in x])
    xdot = np.hstack([result.qd, result.qdd]) if f is None else np.array([f(xk) for xk in x])
    vdot_model = np.array([gradient(v, xk, method) @ fk for xk, fk in zip(x, xdot)])
    vdot_state = np.gradient(vals, result.t) if vals.size > 1 else np.zeros_like(vals)
    return RunLyapunov(result.t, vals, vdot_state, vdot_model)


# -- the checker ---------------------------------------------------------------------------

@dataclass
class CheckOutcome:
    """One of the conditions of Lyapunov's method (Section 10.7) and what was found.

    ``passed`` is None when the check could not be made (e.g. no run). The
    worst state is the strongest counterexample when the check fails, and the
    least favourable sampled state when it passes.
    """

    name: str
    passed: Optional[bool]
    message: str
    worst_state: Optional[np.ndarray] = None
    worst_value: Optional[float] = None

    def __post_init__(self) -> None:
        if self.passed is not None:
            self.passed = bool(self.passed)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "passed": self.passed, "message": self.message,
                "worst_state": None if self.worst_state is None else [float(a) for a in self.worst_state],
                "worst_value": None if self.worst_value is None else float(self.worst_value)}


@dataclass
class LyapunovReport:
    """The verdict of :func:`check_lyapunov`.

    ``stable`` needs v(0) = 0, v > 0 elsewhere, vdot <= 0 at the sampled
    states and v non-increasing along the runs; ``asymptotically_stable``
    adds the LaSalle step (the only state in {vdot = 0} where the system can
    remain is the equilibrium). Both hold in the sampled region only.
    """

    equilibrium: np.ndarray
    zero_at_equilibrium: CheckOutcome
    positive_definite: CheckOutcome
    vdot_nonpositive: CheckOutcome
    runs: CheckOutcome
    lasalle: CheckOutcome
    skipped_states: int = 0

    @property
    def checks(self) -> list[CheckOutcome]:
        return [self.zero_at_equilibrium, self.positive_definite, self.vdot_nonpositive, self.runs, self.lasalle]

    @property
    def stable(self) -> bool:
        return all(c.passed is not False for c in self.checks[:4]) and self.positive_definite.passed is True

    @property
    def asymptotically_stable(self) -> bool:
        return self.stable and self.lasalle.passed is True

    @property
    def failed(self) -> list[str]:
        return [c.name for c in self.checks if c.passed is False]

    def summary(self) -> str:
        verdict = ("asymptotically stable" if self.asymptotically_stable else
                   "stable (not shown asymptotic)" if self.stable else "not shown stable")
        lines = [f"{verdict} about x* = {np.round(self.equilibrium, 6).tolist()}"]
        lines += [f"[{'pass' if c.passed else 'FAIL' if c.passed is False else 'skip'}] {c.name}: {c.message}"
                  for c in self.checks]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        return {"equilibrium": self.equilibrium.tolist(), "stable": self.stable,
                "asymptotically_stable": self.asymptotically_stable, "failed": self.failed,
                "skipped_states": self.skipped_states, "checks": [c.to_dict() for c in self.checks]}


def _fmt(x: np.ndarray) -> str:
    return "[" + ", ".join(f"{a:.4g}" for a in np.asarray(x, dtype=float)) + "]"


def check_lyapunov(v: Candidate, f: VectorField, equilibrium: Any, *, region: Any = 1.0, samples: int = 1000,
                   runs: int = 3, run_duration: float = 5.0, n_positions: Optional[int] = None, seed: int = 0,
                   method: str = "central", v_rtol: float = 1e-6, vdot_rtol: float = 1e-6,
                   rest_tol: float = 1e-8) -> LyapunovReport:
    """Check a candidate Lyapunov function v(x) for the closed loop xdot = f(x) (Section 10.7).

    The conditions are tested on states drawn in the box
    ``equilibrium +- region`` (half of them uniformly, half at log-uniform
    distances 1e-3..1 of the box, to probe the neighbourhood of x*):

    1. v(x*) = 0;
    2. v(x) > 0 for x != x*: besides the samples, v is minimised on spheres
       about x* (in box-scaled coordinates) from the least positive samples,
       so a positive *semi*definite v (e.g. 1/2 E^T Kp E alone, which is zero
       for any velocity when E = 0) is caught; the verdict is "not positive
       definite" when min v on a sphere of scaled radius r is below
       ``v_rtol`` times its median over the samples (both divided by r^2);
    3. vdot = grad v . f <= 0 at every sample, up to ``vdot_rtol`` |grad v| |f|
       (the gradient's differencing error is ~1e-10 of that);
    4. v does not increase (beyond 1e-6 of its start) along ``runs``
       integrations of xdot = f(x) from random starts in the box (DOP853);
    5. LaSalle (Example 10.5, eqs. 10.50-10.51): on the set {vdot = 0} the
       system can stay only where it is at rest, xdot = 0. Rest states
       (q random, qd = 0, using the first ``n_positions`` coordinates as q;
       default half the state) and the samples where vdot ~ 0 seed a search
       for zeros of f in the box (least squares); a zero other than x* is a
       place where the system can get stuck, and the check fails there.

    Returns
    -------
    LyapunovReport
        Each condition with its verdict and worst (counter)example state.
    """
    x_star = np.asarray(equilibrium, dtype=float).reshape(-1)
    m = x_star.size
    w = np.broadcast_to(np.asarray(region, dtype=float), (m,)).astype(float)
    if np.any(w <= 0) or not np.all(np.isfinite(w)):
        raise InputError(f"region must hold finite positive half-widths, got {np.asarray(region).tolist()}")
    if samples < 10:
        raise InputError(f"samples must be >= 10, got {samples}")
    if n_positions is None:
        n_positions = m // 2 if m % 2 == 0 else 0
    rng = np.random.default_rng(seed)
    lo, hi = x_star - w, x_star + w

    def scaled_norm(x: np.ndarray) -> float:
        return float(np.linalg.norm((x - x_star) / w))

    # -- samples ---------------------------------------------------------------------------
    u = rng.uniform(-1.0, 1.0, (samples, m))
    radius = np.ones(samples)
    half = samples // 2
    radius[half:] = 10.0 ** rng.uniform(-3.0, 0.0, samples - half)
    xs = x_star + u * radius[:, None] * w
    vals, vdots, scales, keep = [], [], [], []
    skipped = 0
    for x in xs:
        try:
            fx = np.asarray(f(x), dtype=float)
            vx = float(v(x))
            g = gradient(v, x, method)
        except (DynamicsError, ArithmeticError, np.linalg.LinAlgError):
            skipped += 1
            continue
        vals.append(vx)
        vdots.append(float(g @ fx))
        scales.append(float(np.linalg.norm(g) * np.linalg.norm(fx)))
        keep.append(x)
    if len(keep) < 10:
        raise DynamicsError(f"only {len(keep)} of {samples} sampled states could be evaluated; shrink the region")
    xs = np.array(keep)
    vals, vdots, scales = np.array(vals), np.array(vdots), np.array(scales)
    d2 = np.array([scaled_norm(x) ** 2 for x in xs])

    # -- 1. v(x*) = 0 ----------------------------------------------------------------------
    v0 = float(v(x_star))
    vscale = float(np.max(np.abs(vals))) or 1.0
    ok0 = bool(abs(v0) <= v_rtol * vscale)
    zero = CheckOutcome("v(x*) = 0", ok0, f"v(x*) = {v0:.3g}" + ("" if ok0 else
                        f", not zero (largest sampled |v| = {vscale:.3g})"), x_star.copy(), v0)

    # -- 2. positive definiteness ----------------------------------------------------------
    ratio = (vals - v0) / d2
    typical = float(np.median(np.abs(ratio))) or 1.0
    i_worst = int(np.argmin(ratio))
    worst_x, worst_ratio = xs[i_worst], float(ratio[i_worst])
    for i in np.argsort(ratio)[:3]:
        r = math.sqrt(d2[i])

        def on_sphere(z: np.ndarray, r: float = r) -> float:
            nz = np.linalg.norm(z)
            if nz == 0:
                return _BIG
            x = x_star + r * w * z / nz
            try:
                return (float(v(x)) - v0) / (r * r)
            except (DynamicsError, ArithmeticError):
                return _BIG

        z0 = (xs[i] - x_star) / w / r
        res = minimize(on_sphere, z0, method="Nelder-Mead",
                       options={"xatol": 1e-10, "fatol": 1e-16 * typical, "maxiter": 400 * m, "maxfev": 400 * m})
        if res.fun < worst_ratio:
            worst_ratio = float(res.fun)
            worst_x = x_star + r * w * res.x / np.linalg.norm(res.x)
    # Isolated zeros away from x* (e.g. another inverse-kinematics branch with the same
    # tool pose): descend the ratio itself inside the box from the least positive samples.
    for i in np.argsort(ratio)[:5]:

        def free_ratio(x: np.ndarray) -> float:
            x = np.clip(x, lo, hi)
            d = scaled_norm(x)
            if d < 1e-3:
                return _BIG
            try:
                return (float(v(x)) - v0) / (d * d)
            except (DynamicsError, ArithmeticError):
                return _BIG

        res = minimize(free_ratio, xs[i], method="Nelder-Mead",
                       options={"xatol": 1e-10, "fatol": 1e-16 * typical, "maxiter": 400 * m, "maxfev": 400 * m})
        if res.fun < worst_ratio:
            worst_ratio = float(res.fun)
            worst_x = np.clip(res.x, lo, hi)
    ok_pd = bool(worst_ratio > v_rtol * typical)
    worst_v = float(v(worst_x))
    if ok_pd:
        msg = (f"v > 0 at all {len(xs)} sampled states; least v / r^2 = {worst_ratio:.3g} "
               f"(median {typical:.3g}) at x = {_fmt(worst_x)}")
    elif worst_v - v0 <= 0:
        msg = f"v = {worst_v:.3g} <= v(x*) at x = {_fmt(worst_x)} (scaled distance {scaled_norm(worst_x):.3g} from x*)"
    else:
        msg = (f"v is not positive definite: v / r^2 falls to {worst_ratio:.3g} (median {typical:.3g}) at "
               f"x = {_fmt(worst_x)} (scaled distance {scaled_norm(worst_x):.3g} from x*), where v = {worst_v:.3g}: "
               "v is zero to rounding there, away from x*")
    pd = CheckOutcome("v > 0 away from x*", ok_pd, msg, worst_x, worst_v)

    # -- 3. vdot <= 0 ----------------------------------------------------------------------
    excess = vdots - vdot_rtol * scales
    j = int(np.argmax(excess))
    ok_vd = bool(excess[j] <= 0)
    msg = (f"vdot <= 0 at all sampled states; largest vdot = {vdots[j]:.3g} at x = {_fmt(xs[j])}" if ok_vd else
           f"vdot = {vdots[j]:.3g} > 0 at x = {_fmt(xs[j])}")
    vdot_check = CheckOutcome("vdot <= 0", ok_vd, msg, xs[j].copy(), float(vdots[j]))

    # -- 4. runs -----------------------------------------------------------------------------
    if runs > 0:
        worst_rise, worst_start, finals = -np.inf, None, []
        failures = []
        for _ in range(runs):
            x0 = x_star + rng.uniform(0.3, 1.0, m) * rng.choice([-1.0, 1.0], m) * w
            def escaped(_t: float, x: np.ndarray) -> float:   # stop a run that leaves 1000x the box
                return 1e3 - float(np.max(np.abs((x - x_star) / w)))

            escaped.terminal = True  # type: ignore[attr-defined]
            try:
                sol = solve_ivp(lambda _t, x: f(x), (0.0, run_duration), x0, method="DOP853", rtol=1e-10,
                                atol=1e-12 * float(np.max(w)), t_eval=np.linspace(0.0, run_duration, 401),
                                events=escaped)
            except (DynamicsError, ArithmeticError, np.linalg.LinAlgError) as exc:
                failures.append(f"run from {_fmt(x0)} failed: {exc}")
                continue
            if not sol.success:
                failures.append(f"run from {_fmt(x0)} failed: {sol.message}")
                continue
            vr = np.array([float(v(x)) for x in sol.y.T])
            rise = float(np.max(np.maximum.accumulate(vr) - vr[0])) / max(abs(vr[0] - v0), 1e-300)
            finals.append(scaled_norm(sol.y[:, -1]))
            if rise > worst_rise:
                k = int(np.argmax(vr))
                worst_rise, worst_start, worst_state = rise, x0, sol.y[:, k]
        if worst_start is None:
            runs_check = CheckOutcome("v non-increasing along runs", None, "; ".join(failures) or "no run")
        else:
            ok_runs = bool(worst_rise <= 1e-6)
            msg = (f"{len(finals)} runs of {run_duration:g} s: largest rise of v {worst_rise:.2g} of its start "
                   f"(from x0 = {_fmt(worst_start)}); final scaled distances to x* "
                   + ", ".join(f"{d:.2g}" for d in finals))
            if failures:
                msg += "; " + "; ".join(failures)
            runs_check = CheckOutcome("v non-increasing along runs", ok_runs, msg, worst_state, worst_rise)
    else:
        runs_check = CheckOutcome("v non-increasing along runs", None, "no runs requested")

    # -- 5. LaSalle -------------------------------------------------------------------------
    lasalle = _lasalle(v, f, x_star, w, xs, vdots, scales, n_positions, rng, method, rest_tol, vdot_rtol)
    return LyapunovReport(x_star, zero, pd, vdot_check, runs_check, lasalle, skipped)


def _lasalle(v: Candidate, f: VectorField, x_star: np.ndarray, w: np.ndarray, xs: np.ndarray, vdots: np.ndarray,
             scales: np.ndarray, n_pos: int, rng: np.random.Generator, method: str, rest_tol: float,
             vdot_rtol: float) -> CheckOutcome:
    """Search {vdot = 0} for states where the system can remain other than x* (see check_lyapunov)."""
    m = x_star.size
    seeds = [x for x, vd, s in zip(xs, vdots, scales) if abs(vd) <= vdot_rtol * s]
    if n_pos > 0:
        for _ in range(200):
            x = x_star + rng.uniform(-1.0, 1.0, m) * w
            x[n_pos:] = x_star[n_pos:]
            try:
                vd = gradient(v, x, method) @ np.asarray(f(x), dtype=float)
                s = np.linalg.norm(gradient(v, x, method)) * np.linalg.norm(f(x))
            except (DynamicsError, ArithmeticError, np.linalg.LinAlgError):
                continue
            if abs(vd) <= vdot_rtol * max(s, 1e-300):
                seeds.append(x)
    if not seeds:
        return CheckOutcome("LaSalle: rests only at x*", True,
                            "no sampled state away from x* has vdot = 0: no LaSalle step is needed")
    fscale = float(np.median([np.linalg.norm(f(x)) for x in xs[: min(len(xs), 200)]])) or 1.0

    def residual(x: np.ndarray) -> np.ndarray:
        try:
            return np.asarray(f(x), dtype=float) / fscale
        except (DynamicsError, ArithmeticError, np.linalg.LinAlgError):
            return np.full(m, 1e6)

    # The most promising seeds: smallest |f|, then a spread of others.
    seeds = np.array(seeds)
    order = np.argsort([np.linalg.norm(residual(x)) for x in seeds])
    picks = list(order[:6]) + list(rng.choice(order, size=min(6, len(order)), replace=False))
    best = None
    for k in dict.fromkeys(picks):
        x0 = np.clip(seeds[k], x_star - w, x_star + w)
        try:
            sol = least_squares(residual, x0, bounds=(x_star - w * (1 + 1e-9), x_star + w * (1 + 1e-9)),
                                xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=200 * m)
        except (DynamicsError, ValueError):
            continue
        r = float(np.linalg.norm(sol.fun))
        dist = float(np.linalg.norm((sol.x - x_star) / w))
        if r <= rest_tol and dist > 1e-6:
            if best is None or dist > best[1]:
                best = (sol.x, dist, r)
    n_seeds = len(seeds)
    if best is None:
        return CheckOutcome("LaSalle: rests only at x*", True,
                            f"searched {n_seeds} states with vdot = 0 for rest points (xdot = 0): only x* found, "
                            "so the system cannot remain anywhere else and the stability is asymptotic")
    x_e, dist, r = best
    return CheckOutcome("LaSalle: rests only at x*", False,
                        f"the system can rest at x = {_fmt(x_e)} (xdot = 0 there, |xdot| = {r * fscale:.2g}; "
                        f"scaled distance {dist:.3g} from x*) where vdot = 0: it can get stuck away from the "
                        "equilibrium, so stability is not asymptotic", x_e, float(v(x_e)))
