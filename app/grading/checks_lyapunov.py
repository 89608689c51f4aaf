"""Check types for the "prove stability" exercises 10.11-10.14 and 10.16 (Section 10.7).

The student supplies a control law ``control(t, q, qd, q_d, qd_d, qdd_d)``, a
candidate Lyapunov function ``v(q, qd)`` and its rate ``vdot(q, qd)``. A
proof cannot be checked by a program; what is checked here, all on the
trusted side, is what the proof asserts:

* ``lyapunov_control_law`` -- the student's law equals the book's law (the
  trusted formula in :data:`LAWS`) at sampled states; the difference is
  explained in terms of the law's parts (a missing G(Theta), a wrong sign...);
* ``lyapunov_positive`` -- v(x*) = 0 and v > 0 away from x* in a box about
  the equilibrium (random states, states with only the position or only the
  velocity off, and a short search on spheres about x* for the least v / r^2,
  which catches a positive *semi*definite v such as 1/2 E^T Kp E alone);
* ``lyapunov_decrease`` -- dv/dt <= 0 along the TRUE closed loop (true plant
  under the book's law, not the student's code): the rate is the directional
  central difference (v(x + h f) - v(x - h f)) / 2h with f the closed-loop
  vector field (eq. 10.35), so only v comes from the student;
* ``lyapunov_runs`` -- v never rises along simulated runs of the true
  closed loop (the 1 kHz sampled-data loop of the simulator);
* ``lyapunov_rate`` -- the student's vdot formula equals that measured rate;
* ``lyapunov_converges`` -- the true plant under the *student's* law comes to
  rest at the equilibrium (joint angles, or the tool point for 10.16).

Counterexamples are reported with the state, e.g. "v = -0.3 < 0 at
theta = (0.2, -0.1), thd = (0, 0)".

This module is imported by :mod:`app.grading.checks` while that module is
still loading (just before its ``CheckSpec`` union): the names defined above
that point are imported directly, its helpers (``_fmt``, ``_plot``,
``_run_failed``) are looked up on the module when a check runs.
"""

from __future__ import annotations

import json
import math
import threading
from typing import TYPE_CHECKING, Any, Callable, Literal, Optional

import numpy as np
from pydantic import Field
from scipy.optimize import minimize

from app.control.base import Controller, ControllerParams
from app.dynamics import get_model
from app.arms.base import Model
import app.grading.check_base as _checks
from app.grading.check_base import _Check, _Spec
from app.grading.controllers import StudentControlLaw
from app.grading.expr import Term, diagnose_terms
from app.grading.references import simulate_trusted
from app.grading.report import CheckResult

if TYPE_CHECKING:
    from app.grading.check_base import Context

__all__ = ["LAWS", "LyapunovControlLawCheck", "LyapunovPositiveCheck", "LyapunovDecreaseCheck",
           "LyapunovRunsCheck", "LyapunovRateCheck", "LyapunovConvergesCheck", "LYAPUNOV_CHECK_TYPES",
           "trusted_law", "TrustedLaw"]

LawName = Literal["exercise_10_11", "exercise_10_12", "exercise_10_13", "exercise_10_14", "exercise_10_16"]


# -- the trusted laws ---------------------------------------------------------------------------
#: A law: (plant, estimate, kp, kv, q_goal) -> (tau(q, qd), [(term name, term(q, qd), in the law?[, the law's
#: term it is a wrong form of])])
LawBuilder = Callable[[Model, Model, np.ndarray, np.ndarray, np.ndarray],
                      tuple[Callable[[np.ndarray, np.ndarray], np.ndarray], list[tuple[str, Callable, bool]]]]


def _law_10_11(plant: Model, est: Model, kp: np.ndarray, kv: np.ndarray, goal: np.ndarray):
    # Exercise 10.11: tau = -Kp Theta - M(Theta) Kv Thetadot + G(Theta), written with E = Theta_d - Theta.
    terms = [("K_p E", lambda q, qd: kp * (goal - q), True),
             ("-M(Theta) K_v thd", lambda q, qd: -plant.mass_matrix(q) @ (kv * qd), True),
             ("G(Theta)", lambda q, qd: plant.gravity(q), True),
             ("-K_v thd (without M)", lambda q, qd: -kv * qd, False)]
    return _sum(terms), terms


def _law_10_12(plant: Model, est: Model, kp: np.ndarray, kv: np.ndarray, goal: np.ndarray):
    # Exercise 10.12: tau = -Kp Theta - M-hat(Theta) Kv Thetadot + G(Theta) (the true gravity).
    terms = [("K_p E", lambda q, qd: kp * (goal - q), True),
             ("-M_hat(Theta) K_v thd", lambda q, qd: -est.mass_matrix(q) @ (kv * qd), True),
             ("G(Theta)", lambda q, qd: plant.gravity(q), True),
             ("-M(Theta) K_v thd (the true mass matrix, unknown to the controller)",
              lambda q, qd: -plant.mass_matrix(q) @ (kv * qd), False),
             ("G_hat(Theta) (the estimate's gravity)", lambda q, qd: est.gravity(q), False)]
    return _sum(terms), terms


def _law_10_13(plant: Model, est: Model, kp: np.ndarray, kv: np.ndarray, goal: np.ndarray):
    # Exercise 10.13: tau = -M(Theta) [Kp Theta + Kv Thetadot] + G(Theta).
    terms = [("M(Theta) K_p E", lambda q, qd: plant.mass_matrix(q) @ (kp * (goal - q)), True),
             ("-M(Theta) K_v thd", lambda q, qd: -plant.mass_matrix(q) @ (kv * qd), True),
             ("G(Theta)", lambda q, qd: plant.gravity(q), True),
             ("K_p E (without M)", lambda q, qd: kp * (goal - q), False),
             ("-K_v thd (without M)", lambda q, qd: -kv * qd, False)]
    return _sum(terms), terms


def _law_10_14(plant: Model, est: Model, kp: np.ndarray, kv: np.ndarray, goal: np.ndarray):
    # Exercise 10.14: tau = -M-hat(Theta) [Kp Theta + Kv Thetadot] + G(Theta).
    terms = [("M_hat(Theta) K_p E", lambda q, qd: est.mass_matrix(q) @ (kp * (goal - q)), True),
             ("-M_hat(Theta) K_v thd", lambda q, qd: -est.mass_matrix(q) @ (kv * qd), True),
             ("G(Theta)", lambda q, qd: plant.gravity(q), True),
             ("M(Theta) K_p E (the true mass matrix)", lambda q, qd: plant.mass_matrix(q) @ (kp * (goal - q)),
              False),
             ("-M(Theta) K_v thd (the true mass matrix)", lambda q, qd: -plant.mass_matrix(q) @ (kv * qd), False),
             ("G_hat(Theta) (the estimate's gravity)", lambda q, qd: est.gravity(q), False)]
    return _sum(terms), terms


def _law_10_16(plant: Model, est: Model, kp: np.ndarray, kv: np.ndarray, goal: np.ndarray):
    # Exercise 10.16, Fig. 10.13 with velocity feedback: tau = J^T (Kp dX - Kv J thd) + G, dX = X_d - X(Theta).
    chi_d = plant.tool_pose(goal)
    terms = [("J^T K_p dX", lambda q, qd: plant.jacobian(q).T @ (kp * (chi_d - plant.tool_pose(q))), True),
             ("-J^T K_v J thd", lambda q, qd: -plant.jacobian(q).T @ (kv * (plant.jacobian(q) @ qd)), True),
             ("G(Theta)", lambda q, qd: plant.gravity(q), True),
             # wrong forms: joint-space damping, and the inverse Jacobian in place of its transpose
             # (-J^-1 K_v J thd is -K_v thd when K_v is a multiple of I, so it needs no term of its own)
             ("-K_v thd (joint-space damping)", lambda q, qd: -kv * qd, False, "-J^T K_v J thd"),
             ("J^-1 K_p dX (the inverse Jacobian)",
              lambda q, qd: _inverse_jacobian(plant, q, kp * (chi_d - plant.tool_pose(q))), False, "J^T K_p dX")]
    return _sum(terms), terms


def _inverse_jacobian(plant: Model, q: np.ndarray, force: np.ndarray) -> np.ndarray:
    """J(q)^-1 force, or least squares where J is singular (only used to name a student's slip)."""
    return np.linalg.lstsq(plant.jacobian(q), force, rcond=None)[0]


def _sum(terms: list[tuple[str, Callable, bool]]) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    parts = [f for _, f, inside, *_ in terms if inside]
    return lambda q, qd: sum(f(q, qd) for f in parts)


#: law name -> builder (the book's laws; equation of each in its exercise)
LAWS: dict[str, LawBuilder] = {"exercise_10_11": _law_10_11, "exercise_10_12": _law_10_12,
                               "exercise_10_13": _law_10_13, "exercise_10_14": _law_10_14,
                               "exercise_10_16": _law_10_16}


class TrustedLaw(Controller):
    """One of :data:`LAWS` as a controller, for trusted simulations of the true closed loop."""

    name = "trusted_lyapunov_law"
    description = "The book's regulator of Exercises 10.11-10.16 (grader side)"
    Params = ControllerParams

    def __init__(self, model: Model, tau: Callable[[np.ndarray, np.ndarray], np.ndarray], dt: float = 1e-3):
        self._tau = tau
        super().__init__(model, None, dt)

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        return self._tau(q, qd)


# -- specs ----------------------------------------------------------------------------------------
class _LyapunovCheck(_Check):
    law: LawName = Field(description="the book's law of the exercise (trusted)")
    kp: list[float] = Field(min_length=1, description="diagonal of Kp (per joint, or per task coordinate for 10.16)")
    kv: list[float] = Field(min_length=1, description="diagonal of Kv")
    estimate: dict[str, float] = Field(default_factory=dict, description="parameters of M-hat's model that differ")
    params: dict[str, Any] = Field(default_factory=dict, description="plant parameters over the exercise's")
    goal: Optional[list[float]] = Field(None, description="equilibrium joint angles Theta* (default 0); for 10.16 "
                                                           "the tool goal is X_d = X(Theta*)")
    q_box: list[float] = Field(min_length=1, description="half-widths of the sampled box in Theta about Theta*")
    qd_box: list[float] = Field(min_length=1, description="half-widths of the sampled box in Theta-dot")


class LyapunovControlLawCheck(_LyapunovCheck):
    """control() equals the book's law at sampled states of the box."""

    type: Literal["lyapunov_control_law"]
    samples: int = Field(12, ge=1, le=200)
    rtol: float = 1e-6
    atol: float = 1e-8

    def uses(self) -> list[str]:
        return ["control"]


class LyapunovPositiveCheck(_LyapunovCheck):
    """v(x*) = 0 and v > 0 elsewhere in the box."""

    type: Literal["lyapunov_positive"]
    function: str = "v"
    samples: int = Field(120, ge=10, le=2000)
    search_evals: int = Field(150, ge=0, le=2000, description="v calls of each sphere search")
    v_rtol: float = Field(1e-6, description="v / r^2 must exceed this fraction of its median")

    def uses(self) -> list[str]:
        return [self.function]


class LyapunovDecreaseCheck(_LyapunovCheck):
    """dv/dt <= 0 along the true closed loop at sampled states."""

    type: Literal["lyapunov_decrease"]
    function: str = "v"
    samples: int = Field(150, ge=10, le=2000)
    vdot_rtol: float = Field(1e-6, description="allowed vdot > 0, as a fraction of |v - v(x*)| |f| / r "
                                               "(about |grad v| |f| / 2; differencing error is ~1e-10 of it)")

    def uses(self) -> list[str]:
        return [self.function]


class RunStart(_Spec):
    """A run of the closed loop from (q0, qd0), the set point being the equilibrium."""

    label: str = ""
    q0: list[float]
    qd0: Optional[list[float]] = None
    duration: float = Field(2.0, gt=0, le=20)


class LyapunovRunsCheck(_LyapunovCheck):
    """v non-increasing along simulated runs of the true closed loop."""

    type: Literal["lyapunov_runs"]
    function: str = "v"
    cases: list[RunStart] = Field(min_length=1)
    points_per_run: int = Field(200, ge=10, le=2000, description="states of each run at which v is evaluated")
    rise_rtol: float = Field(1e-6, description="allowed rise of v, as a fraction of v(start) - v(x*)")

    def uses(self) -> list[str]:
        return [self.function]


class LyapunovRateCheck(_LyapunovCheck):
    """The student's vdot(q, qd) equals the rate of their v along the true closed loop."""

    type: Literal["lyapunov_rate"]
    function: str = "v"
    rate_function: str = "vdot"
    samples: int = Field(30, ge=1, le=500)
    rtol: float = Field(1e-5, description="allowed |vdot - measured| / (|v - v(x*)| |f| / r)")

    def uses(self) -> list[str]:
        return [self.function, self.rate_function]


class LyapunovConvergesCheck(_LyapunovCheck):
    """The true plant under the student's control() comes to rest at the equilibrium."""

    type: Literal["lyapunov_converges"]
    cases: list[RunStart] = Field(min_length=1)
    target: Literal["joints", "tool"] = Field("joints", description="'tool': only X(Theta) -> X_d is required "
                                                                     "(10.16: either elbow branch)")
    final_error: float = Field(1e-3, gt=0, description="bound on |Theta - Theta*| (or |X - X_d|) at the end")
    final_rate: float = Field(1e-2, gt=0, description="bound on |Theta-dot| at the end")

    def uses(self) -> list[str]:
        return ["control"]


# -- shared helpers ----------------------------------------------------------------------------------
class _Setup:
    """Plant, estimate, gains, equilibrium and the true closed-loop field of a check."""

    def __init__(self, check: _LyapunovCheck, ctx: "Context"):
        ex = ctx.exercise
        self.plant = get_model(ex.meta.model, {**ex.meta.params, **check.params})
        self.estimate = self.plant.with_params(**check.estimate) if check.estimate else self.plant
        n = self.n = self.plant.n
        self.goal = np.zeros(n) if check.goal is None else np.asarray(check.goal, dtype=float)
        kp, kv = np.asarray(check.kp, dtype=float), np.asarray(check.kv, dtype=float)
        self.tau, self.terms = LAWS[check.law](self.plant, self.estimate, kp, kv, self.goal)
        self.x_star = np.concatenate([self.goal, np.zeros(n)])
        self.w = np.concatenate([np.broadcast_to(check.q_box, (n,)), np.broadcast_to(check.qd_box, (n,))]).astype(float)
        self.names = ex.meta.state_names

    def f(self, x: np.ndarray) -> np.ndarray:
        """The true closed loop xdot = (qd, qdd) under the book's law (eq. 10.35)."""
        q, qd = x[: self.n], x[self.n:]
        return np.concatenate([qd, self.plant.forward_dynamics(q, qd, self.tau(q, qd))])

    def where(self, x: np.ndarray) -> str:
        n = self.n
        q, qd = x[:n], x[n:]
        qs = "(" + ", ".join(f"{a:.4g}" for a in q) + ")"
        qds = "(" + ", ".join(f"{a:.4g}" for a in qd) + ")"
        return f"theta = {qs}, thd = {qds}" if n > 1 else f"theta = {q[0]:.4g}, thd = {qd[0]:.4g}"

    def scaled(self, x: np.ndarray) -> float:
        return float(np.linalg.norm((x - self.x_star) / self.w))

    def draw(self, rng: np.random.Generator, count: int, structured: bool = True) -> np.ndarray:
        """States in the box: uniform, at log-uniform distances 1e-3..1, and (structured) with only
        the position or only the velocity off the equilibrium."""
        m = 2 * self.n
        k = count // 4 if structured else 0
        u = rng.uniform(-1.0, 1.0, (count, m))
        half = (count - 2 * k) // 2
        r = np.ones(count)
        r[half:count - 2 * k] = 10.0 ** rng.uniform(-3.0, 0.0, count - 2 * k - half)
        u *= r[:, None]
        if k:
            u[count - 2 * k:count - k, : self.n] = 0.0  # at Theta*, moving
            u[count - k:, self.n:] = 0.0                # at rest, displaced
        return self.x_star + u * self.w


def _v(ctx: "Context", name: str, s: _Setup, x: np.ndarray) -> float:
    n = s.n
    q, qd = x[:n], x[n:]
    args = (q[0], qd[0]) if n == 1 else (q, qd)
    return float(ctx.session.call(name, *args, expect_shape=(), timeout=ctx.left()))


def _rate(ctx: "Context", name: str, s: _Setup, x: np.ndarray, v0: float,
          vx: float | None = None) -> tuple[float, float, np.ndarray]:
    """(measured dv/dt along the true closed loop at x, its tolerance scale, f(x)); ``vx``: v(x) if known."""
    fx = s.f(x)
    fs = float(np.linalg.norm(fx / s.w))
    if fs == 0.0:
        return 0.0, 0.0, fx
    # A step of 6e-6 (box-scaled) along f: central-difference truncation and rounding are both
    # ~1e-11 of |grad v| |f| for a smooth v.
    h = 6e-6 * max(1.0, float(np.max(np.abs(x / s.w)))) / fs
    rate = (_v(ctx, name, s, x + h * fx) - _v(ctx, name, s, x - h * fx)) / (2.0 * h)
    r = max(s.scaled(x), 1e-12)
    scale = abs((_v(ctx, name, s, x) if vx is None else vx) - v0) * fs / r
    return rate, scale, fx


# -- implementations --------------------------------------------------------------------------------
def _diag(values: list[float]) -> str:
    """``diag(40, 20)``: a diagonal gain as feedback names it."""
    return "diag(" + ", ".join(f"{v:g}" for v in values) + ")"


def _run_control_law(check: LyapunovControlLawCheck, ctx: "Context") -> CheckResult:
    s = _Setup(check, ctx)
    xs = s.draw(ctx.rng, check.samples, structured=False)
    n = s.n
    zeros = np.zeros(n)
    got, need = [], []
    for x in xs:
        q, qd = x[:n], x[n:]
        got.append(ctx.session.call("control", 0.0, q, qd, s.goal, zeros, zeros, expect_shape=(n,),
                                    timeout=ctx.left()))
        need.append(s.tau(q, qd))
    got, need = np.array(got), np.array(need)
    err = np.abs(got - need).max(axis=1)
    bound = (check.atol + check.rtol * np.abs(need)).max(axis=1)
    bad = err > bound
    law = check.law.replace("exercise_", "Exercise ").replace("_", ".")
    if not bad.any():
        return CheckResult(check.name, check.type, check.points, check.points, True,
                           f"control() equals the law of {law} at {check.samples} sampled states.", check.visibility)
    terms = [Term(name, "0", inside, *variant) for name, _, inside, *variant in s.terms]
    basis = np.column_stack([np.concatenate([f(x[:n], x[n:]) for x in xs]) for _, f, *_ in s.terms])
    explained = diagnose_terms((got - need).reshape(-1), basis, terms, "your law",
                               float(np.max(np.abs(need))) + 1.0)
    i = int(np.argmax(err / np.maximum(bound, 1e-300)))
    head = "; ".join(explained) if explained else f"control() is not the law of {law}"
    # the gains are named with their numbers: with per-student variants they differ between students
    msg = (f"{head}: at {s.where(xs[i])} (goal theta_d = {_checks._fmt(s.goal)}) you give "
           f"tau = {_checks._fmt(got[i])}, the law with K_p = {_diag(check.kp)} and K_v = {_diag(check.kv)} "
           f"gives {_checks._fmt(need[i])} ({int(bad.sum())} of {check.samples} sampled states differ)")
    return CheckResult(check.name, check.type, 0.0, check.points, False, msg, check.visibility)


def _run_positive(check: LyapunovPositiveCheck, ctx: "Context") -> CheckResult:
    s = _Setup(check, ctx)
    v0 = _v(ctx, check.function, s, s.x_star)
    xs = s.draw(ctx.rng, check.samples)
    vals = np.array([_v(ctx, check.function, s, x) for x in xs])
    d2 = np.array([s.scaled(x) ** 2 for x in xs])
    vscale = float(np.max(np.abs(vals))) or 1.0
    details = {"samples": check.samples, "v_at_equilibrium": v0}
    if abs(v0) > 1e-9 * vscale + 1e-12:
        return CheckResult(check.name, check.type, 0.0, check.points, False,
                           f"v = {v0:.4g} at the equilibrium {s.where(s.x_star)}; a Lyapunov function must be 0 "
                           "there (subtract the constant)", check.visibility, details=details)
    j = int(np.argmin(vals))
    if vals[j] <= 0:
        return CheckResult(check.name, check.type, 0.0, check.points, False,
                           (f"v = {vals[j]:.4g} < 0" if vals[j] < 0 else "v = 0") + f" at {s.where(xs[j])}: v must be "
                           "positive at every state but the equilibrium"
                           + (" (a function of the position alone is only positive semidefinite)"
                              if np.allclose(xs[j][: s.n], s.goal) else ""),
                           check.visibility, details=details)
    ratio = vals / d2
    typical = float(np.median(ratio))
    worst_ratio, worst_x = float(ratio.min()), xs[int(np.argmin(ratio))]
    # v / r^2 minimised on spheres about x* (box-scaled) from the two least favourable samples:
    # finds directions where v vanishes to second order that random samples only graze.
    for i in np.argsort(ratio)[:2] if check.search_evals else []:
        r = math.sqrt(d2[i])

        def on_sphere(z: np.ndarray, r: float = r) -> float:
            nz = float(np.linalg.norm(z))
            if nz == 0.0:
                return 1e300
            return _v(ctx, check.function, s, s.x_star + r * s.w * z / nz) / (r * r)

        res = minimize(on_sphere, (xs[i] - s.x_star) / s.w / r, method="Nelder-Mead",
                       options={"maxfev": check.search_evals, "xatol": 1e-9, "fatol": 1e-14 * abs(typical)})
        if res.fun < worst_ratio:
            worst_ratio = float(res.fun)
            worst_x = s.x_star + r * s.w * res.x / np.linalg.norm(res.x)
    details.update(least_ratio=worst_ratio, median_ratio=typical)
    if worst_ratio <= check.v_rtol * typical:
        wv = _v(ctx, check.function, s, worst_x)
        msg = ((f"v = {wv:.4g} < 0" if wv < 0 else "v = 0") + f" at {s.where(worst_x)}" if wv <= 0 else
               f"v is not positive definite: v = {wv:.3g} at {s.where(worst_x)}, zero to rounding there "
               f"(v / r^2 = {worst_ratio:.3g} against a median of {typical:.3g})")
        return CheckResult(check.name, check.type, 0.0, check.points, False,
                           msg + ": v must be positive at every state but the equilibrium", check.visibility,
                           details=details)
    box = ", ".join(f"|{k}| <= {w:g}" for k, w in zip(s.names, s.w))
    return CheckResult(check.name, check.type, check.points, check.points, True,
                       f"v = 0 at the equilibrium and v > 0 at {check.samples} sampled states ({box} about it) "
                       f"and on the searched spheres.", check.visibility, details=details)


def _run_decrease(check: LyapunovDecreaseCheck, ctx: "Context") -> CheckResult:
    s = _Setup(check, ctx)
    v0 = _v(ctx, check.function, s, s.x_star)
    xs = s.draw(ctx.rng, check.samples)
    measured = [_rate(ctx, check.function, s, x, v0)[:2] for x in xs]
    rates, scales = np.array([m[0] for m in measured]), np.array([m[1] for m in measured])
    # Where v itself is ~0 away from x* (a v that is not positive definite) the scale vanishes and
    # the O(h^2) differencing residue would pass for a positive rate: floor the scale at 1e-3 of
    # its median (a true positive rate is far above 1e-9 of the typical |grad v| |f|).
    floor = 1e-3 * float(np.median(scales))
    excess = (rates - check.vdot_rtol * np.maximum(scales, floor)) / np.maximum(scales, max(floor, 1e-300))
    bad = int(np.sum(excess > 0))
    worst_i = int(np.argmax(excess))
    box = ", ".join(f"|{k}| <= {w:g}" for k, w in zip(s.names, s.w))
    details = {"samples": check.samples, "largest_rate": float(rates.max())}
    # The plane to draw: the joint the worst rising state is most off in (joint 1 when none rises).
    d = np.abs((xs[worst_i] - s.x_star) / s.w)
    joint = int(np.argmax(d[: s.n] + d[s.n:])) if bad else 0
    plot = _plane(ctx, check, s, v0, floor, joint) if check.visibility != "hidden" else None
    if bad:
        x = xs[worst_i]
        return CheckResult(check.name, check.type, 0.0, check.points, False,
                           f"along the closed loop vdot = {rates[worst_i]:.4g} > 0 at {s.where(x)} (v = "
                           f"{_v(ctx, check.function, s, x):.4g} there): your v increases, so it is not a "
                           f"Lyapunov function for this loop ({bad} of {check.samples} sampled states in "
                           f"{box})", check.visibility, plot, details=details)
    return CheckResult(check.name, check.type, check.points, check.points, True,
                       f"vdot <= 0 along the true closed loop at {check.samples} sampled states ({box}); largest "
                       f"vdot = {rates.max():.3g}.", check.visibility, plot, details=details)


#: Grid points per axis of the state plane on which a decrease check draws the student's v.
PLANE_POINTS = 21


def _plane(ctx: "Context", check: LyapunovDecreaseCheck, s: _Setup, v0: float, floor: float,
           joint: int) -> dict[str, Any] | None:
    """The student's own v over one joint's state plane (theta_j, thd_j; for several joints a slice through
    the equilibrium, the other joints there and at rest) with the grid states where it rises along the true
    closed loop (the rate as :func:`_rate` measures it): Section 10.6's picture -- a run crosses the level
    sets of a Lyapunov function inwards -- drawn with the v handed in, so it shows nothing of the answer key.
    None when the check's time is nearly spent or v fails on the grid (the check's verdict stands)."""
    n, name = s.n, check.function
    if ctx.left() < 2.0:
        return None
    xs = s.x_star[joint] + np.linspace(-s.w[joint], s.w[joint], PLANE_POINTS)
    ys = s.x_star[n + joint] + np.linspace(-s.w[n + joint], s.w[n + joint], PLANE_POINTS)
    z = np.empty((PLANE_POINTS, PLANE_POINTS))  # rows: thd_j, columns: theta_j
    rising: dict[str, list[float]] = {"x": [], "y": []}
    try:
        for i, yv in enumerate(ys):
            for k, xv in enumerate(xs):
                x = s.x_star.copy()
                x[joint], x[n + joint] = xv, yv
                z[i, k] = _v(ctx, name, s, x)
                rate, scale, _ = _rate(ctx, name, s, x, v0, z[i, k])
                if rate > check.vdot_rtol * max(scale, floor):
                    rising["x"].append(float(xv))
                    rising["y"].append(float(yv))
    except Exception:  # noqa: BLE001 -- a v that fails here has failed the check's own states already
        return None
    unit = "rad" if s.plant.angular else "m"
    others = [f"{s.names[j]} = {s.x_star[j]:g}, {s.names[n + j]} = 0" for j in range(n) if j != joint]
    where = f" ({'; '.join(others)})" if others else ""
    return {"kind": "plane", "title": f"{check.name}: level sets of your v over {s.names[joint]}, "
                                      f"{s.names[n + joint]}{where}; red: where it rises",
            "x": xs.tolist(), "y": ys.tolist(), "z": [[float(v) if math.isfinite(v) else None for v in row] for row in z],
            "x_label": f"{s.names[joint]} [{unit}]", "y_label": f"{s.names[n + joint]} [{unit}/s]",
            "rising": rising, "equilibrium": [float(s.x_star[joint]), float(s.x_star[n + joint])]}


_RUNS: dict[str, Any] = {}
_RUNS_LOCK = threading.Lock()


def _trusted_run(check: LyapunovRunsCheck, case: RunStart, s: _Setup, ctx: "Context") -> Any:
    """The true closed loop under the book's law from the case's start (deterministic: cached)."""
    params = {**ctx.exercise.meta.params, **check.params}
    key = json.dumps([ctx.exercise.meta.model, params, check.law, check.kp, check.kv, check.estimate,
                      s.goal.tolist(), case.q0, case.qd0, case.duration], sort_keys=True)
    with _RUNS_LOCK:
        hit = _RUNS.get(key)
    if hit is None:
        hit = simulate_trusted(ctx.exercise.meta.model, params, {"name": "partitioned"},
                               {"type": "setpoint", "q": s.goal.tolist()}, q0=case.q0, qd0=case.qd0,
                               duration=case.duration, controller_obj=TrustedLaw(s.estimate, s.tau))
        with _RUNS_LOCK:
            if len(_RUNS) >= 64:
                _RUNS.pop(next(iter(_RUNS)))
            _RUNS[key] = hit
    return hit


def _run_runs(check: LyapunovRunsCheck, ctx: "Context") -> CheckResult:
    s = _Setup(check, ctx)
    v0 = _v(ctx, check.function, s, s.x_star)
    passed, notes, plot, rises = 0, [], None, []
    for k, case in enumerate(check.cases):
        label = case.label or f"run {k + 1}"
        res = _trusted_run(check, case, s, ctx)
        stop = _checks._run_failed(res)
        if stop:
            notes.append(f"{label}: {stop}")
            continue
        idx = np.unique(np.linspace(0, len(res.t) - 1, check.points_per_run).round().astype(int))
        xs = np.hstack([res.q, res.qd])[idx]
        t = res.t[idx]
        vals = np.array([_v(ctx, check.function, s, x) for x in xs])
        start = vals[0] - v0
        low = np.minimum.accumulate(vals)
        rise = vals - low
        j = int(np.argmax(rise))
        tol = check.rise_rtol * max(abs(start), 1e-12)
        rises.append(float(rise[j]) / max(abs(start), 1e-12))
        if plot is None or rise[j] > tol:
            plot = {"title": f"{check.name}: {label}", "x_label": "t [s]", "y_label": "v", "t": t.tolist(),
                    "series": {"your v along the closed loop": vals.tolist()}}
        if rise[j] > tol:
            i0 = int(np.argmin(vals[: j + 1]))
            notes.append(f"{label}: v rises from {vals[i0]:.4g} at t = {t[i0]:.3f} s to {vals[j]:.4g} at "
                         f"t = {t[j]:.3f} s ({s.where(xs[j])}): along a run of the closed loop a Lyapunov "
                         "function never increases")
        else:
            passed += 1
            notes.append(f"{label}: v falls from {vals[0]:.4g} to {vals[-1]:.4g} and never rises (by more than "
                         f"{check.rise_rtol:g} of its start)")
    ok = passed == len(check.cases)
    return CheckResult(check.name, check.type, round(check.points * passed / len(check.cases), 6), check.points,
                       ok, "\n".join(notes), check.visibility, plot, details={"rise_fraction": rises})


def _run_rate(check: LyapunovRateCheck, ctx: "Context") -> CheckResult:
    s = _Setup(check, ctx)
    v0 = _v(ctx, check.function, s, s.x_star)
    xs = s.draw(ctx.rng, check.samples)
    bad, first = 0, None
    for x in xs:
        rate, scale, _ = _rate(ctx, check.function, s, x, v0)
        n = s.n
        args = (x[0], x[1]) if n == 1 else (x[:n], x[n:])
        got = float(ctx.session.call(check.rate_function, *args, expect_shape=(), timeout=ctx.left()))
        if abs(got - rate) > check.rtol * scale + 1e-10:
            bad += 1
            if first is None:
                first = (x, got, rate)
    if bad:
        x, got, rate = first
        return CheckResult(check.name, check.type, 0.0, check.points, False,
                           f"at {s.where(x)} your {check.rate_function}() = {got:.6g}, but your v changes at "
                           f"the rate {rate:.6g} along the true closed loop ({bad} of {check.samples} states "
                           "differ)", check.visibility)
    return CheckResult(check.name, check.type, check.points, check.points, True,
                       f"{check.rate_function}() equals the rate of v along the closed loop at {check.samples} "
                       "sampled states.", check.visibility)


def _run_converges(check: LyapunovConvergesCheck, ctx: "Context") -> CheckResult:
    s = _Setup(check, ctx)
    ex = ctx.exercise
    passed, notes, plot = 0, [], None
    chi_d = s.plant.tool_pose(s.goal) if check.target == "tool" else None
    for k, case in enumerate(check.cases):
        label = case.label or f"run {k + 1}"
        ctrl = StudentControlLaw(s.plant, ctx.session, ctx.deadline, call_timeout=ctx.call_timeout)
        res = simulate_trusted(ex.meta.model, {**ex.meta.params, **check.params}, {"name": "partitioned"},
                               {"type": "setpoint", "q": s.goal.tolist()}, q0=case.q0, qd0=case.qd0,
                               duration=case.duration, controller_obj=ctrl)
        stop = _checks._run_failed(res)
        if stop:
            notes.append(f"{label}: {stop}")
            continue
        if check.target == "tool":
            err_t = np.array([chi_d - s.plant.tool_pose(q) for q in res.q])
            what = "tool error X_d - X"
        else:
            err_t = res.error
            what = "error E = theta_d - theta"
        e_end = float(np.max(np.abs(err_t[-1])))
        rate_end = float(np.max(np.abs(res.qd[-1])))
        if plot is None or e_end > check.final_error:
            plot = _checks._plot(f"{check.name}: {label}", res.t, {"error": err_t})
            plot["y_label"] = what
        problems = []
        if e_end > check.final_error:
            problems.append(f"after {case.duration:g} s the {what} is {_checks._fmt(err_t[-1])} "
                            f"(allowed {check.final_error:g})")
        if rate_end > check.final_rate:
            problems.append(f"the arm still moves at thd = {_checks._fmt(res.qd[-1])} (allowed {check.final_rate:g})")
        if problems:
            notes.append(f"{label}: " + "; ".join(problems) + " -- it does not come to rest at the equilibrium")
        else:
            passed += 1
            notes.append(f"{label}: at rest at the equilibrium after {case.duration:g} s (|error| {e_end:.2g})")
    ok = passed == len(check.cases)
    return CheckResult(check.name, check.type, round(check.points * passed / len(check.cases), 6), check.points,
                       ok, "\n".join(notes), check.visibility, plot)


#: Union members for ``app.grading.checks.CheckSpec``
LYAPUNOV_SPECS = (LyapunovControlLawCheck, LyapunovPositiveCheck, LyapunovDecreaseCheck, LyapunovRunsCheck,
                  LyapunovRateCheck, LyapunovConvergesCheck)

#: type -> implementation, merged into ``app.grading.checks.CHECK_TYPES``
LYAPUNOV_CHECK_TYPES: dict[str, Callable[[Any, "Context"], CheckResult]] = {
    "lyapunov_control_law": _run_control_law,
    "lyapunov_positive": _run_positive,
    "lyapunov_decrease": _run_decrease,
    "lyapunov_runs": _run_runs,
    "lyapunov_rate": _run_rate,
    "lyapunov_converges": _run_converges,
}


def trusted_law(law: str, plant: Model, estimate: Model | None, kp: Any, kv: Any,
                goal: Any = None) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """tau(q, qd) of one of :data:`LAWS` (for tests and instructors)."""
    goal = np.zeros(plant.n) if goal is None else np.asarray(goal, dtype=float)
    tau, _ = LAWS[law](plant, estimate or plant, np.asarray(kp, dtype=float), np.asarray(kv, dtype=float), goal)
    return tau
