"""Can these equations describe a real mechanism? (Exercise 10.5)

A rigid-body system's equations of motion come from a kinetic energy
1/2 qd^T M(q) qd and a potential P(q) through Lagrange's equations, which
forces structure on the terms of eq. 10.12:

1. **symmetry**: M(q) = M(q)^T -- a kinetic energy only sees the symmetric
   part of M, and Lagrange's equations return exactly that part;
2. **positive definiteness**: M(q) > 0, since the kinetic energy is positive
   for every non-zero velocity;
3. **the energy identity** eq. 10.49: 1/2 qd^T Mdot qd = qd^T V(q, qd): the
   velocity terms do no net work except the part that changes M;
4. **conservative gravity**: G = dP/dq for the model's potential;
5. **dissipative friction**: qd . F(q, qd) >= 0;
6. **passivity**: along any motion the work done by the actuators,
   integral of tau . qd dt, is at least the change of kinetic plus
   potential energy (the difference is the energy friction dissipates).

:func:`check_plausibility` samples configurations, velocities and runs and
reports which of these fail, where, and by how much.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from app.arms.base import DynamicsError, Model

__all__ = ["PlausibilityCheck", "PlausibilityReport", "check_plausibility"]


@dataclass
class PlausibilityCheck:
    """One structural test: verdict (None = not applicable), message, worst state and its residual."""

    name: str
    passed: Optional[bool]
    message: str
    q: Optional[np.ndarray] = None
    qd: Optional[np.ndarray] = None
    residual: Optional[float] = None

    def __post_init__(self) -> None:
        if self.passed is not None:
            self.passed = bool(self.passed)
        if self.residual is not None:
            self.residual = float(self.residual)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "passed": self.passed, "message": self.message,
                "q": None if self.q is None else self.q.tolist(), "qd": None if self.qd is None else self.qd.tolist(),
                "residual": self.residual}


@dataclass
class PlausibilityReport:
    """The result of :func:`check_plausibility`; ``plausible`` if no applicable test fails."""

    model: str
    checks: list[PlausibilityCheck] = field(default_factory=list)

    @property
    def plausible(self) -> bool:
        return all(c.passed is not False for c in self.checks)

    @property
    def failed(self) -> list[str]:
        return [c.name for c in self.checks if c.passed is False]

    def __getitem__(self, name: str) -> PlausibilityCheck:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def summary(self) -> str:
        head = f"{self.model}: " + ("physically plausible" if self.plausible else
                                    "NOT a physical system (fails " + ", ".join(self.failed) + ")")
        return "\n".join([head] + [f"[{'pass' if c.passed else 'FAIL' if c.passed is False else 'n/a'}] "
                                   f"{c.name}: {c.message}" for c in self.checks])

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, "plausible": self.plausible, "failed": self.failed,
                "checks": [c.to_dict() for c in self.checks]}


def _r(x: np.ndarray) -> list[float]:
    return np.round(np.asarray(x, dtype=float), 4).tolist()


def _mdot(model: Model, q: np.ndarray, qd: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """dM/dt = sum_k dM/dq_k qd_k, by a central difference along qd (error ~h^2)."""
    return (model.mass_matrix(q + h * qd, qd) - model.mass_matrix(q - h * qd, qd)) / (2 * h)


def check_plausibility(model: Model, *, samples: int = 200, runs: int = 3, run_duration: float = 1.0,
                       q_range: float = np.pi, qd_range: float = 2.0, seed: int = 0,
                       rtol: float = 1e-6) -> PlausibilityReport:
    """Test a proposed model against the structure every rigid-body system has (Exercise 10.5).

    Parameters
    ----------
    model
        Any :class:`app.arms.base.Model`.
    samples
        Number of random (q, qd) states for the pointwise tests, q drawn
        around ``model.default_state()`` within +-``q_range`` and qd within
        +-``qd_range``; states outside the model's domain are skipped.
    runs, run_duration
        Open-loop runs (RK4, 1 ms steps, a smooth random torque) for the
        passivity test; the work integral is integrated with the same RK4 so
        its error (~1e-9) is far below ``rtol`` times the energies involved.
    rtol
        Relative tolerance of the identities (their numerical residuals are
        ~1e-9; a wrong model misses by order 1).

    Returns
    -------
    PlausibilityReport
        The six checks in the module docstring's order.
    """
    rng = np.random.default_rng(seed)
    n = model.n
    base = np.asarray(model.default_state(), dtype=float)
    states = []
    for _ in range(samples * 3):
        q = base + rng.uniform(-q_range, q_range, n)
        qd = rng.uniform(-qd_range, qd_range, n)
        try:
            model.check_domain(q, qd)
            model.mass_matrix(q, qd)
        except DynamicsError:
            continue
        states.append((q, qd))
        if len(states) == samples:
            break
    report = PlausibilityReport(getattr(model, "name", type(model).__name__))
    if not states:
        report.checks.append(PlausibilityCheck("domain", False, "no sampled state lies in the model's domain"))
        return report

    # 1. symmetry
    worst = max(states, key=lambda s: _asym(model, *s))
    m = model.mass_matrix(*worst)
    a = _asym(model, *worst)
    if n == 1 or a <= rtol:
        report.checks.append(PlausibilityCheck("symmetric M", True, f"M = M^T at all {len(states)} sampled states "
                                               f"(largest relative asymmetry {a:.2g})", residual=a))
    else:
        i, j = np.unravel_index(np.argmax(np.abs(m - m.T)), m.shape)
        i, j = (i, j) if i > j else (j, i)
        report.checks.append(PlausibilityCheck(
            "symmetric M", False, f"M is not symmetric: M[{i},{j}] = {m[i, j]:.4g} but M[{j},{i}] = {m[j, i]:.4g} "
            f"at q = {_r(worst[0])} (no kinetic energy gives such a mass matrix)", worst[0], worst[1], a))

    # 2. positive definiteness (of the symmetric part, which is what the kinetic energy sees)
    eig = [(float(np.linalg.eigvalsh(0.5 * (model.mass_matrix(q, qd) + model.mass_matrix(q, qd).T))[0]), q, qd)
           for q, qd in states]
    lam, q, qd = min(eig, key=lambda e: e[0])
    report.checks.append(PlausibilityCheck(
        "positive definite M", lam > 0,
        (f"smallest eigenvalue of M {lam:.4g} > 0 over the samples (at q = {_r(q)})" if lam > 0 else
         f"M has eigenvalue {lam:.4g} <= 0 at q = {_r(q)}: a non-zero velocity would have no kinetic energy"),
        q, qd, lam))

    # 3. energy identity, eq. 10.49
    res = []
    for q, qd in states:
        lhs = 0.5 * qd @ _mdot(model, q, qd) @ qd
        rhs = qd @ model.velocity_terms(q, qd)
        scale = max(abs(lhs), abs(rhs), abs(qd @ model.mass_matrix(q, qd) @ qd) * float(np.abs(qd).max()), 1e-300)
        res.append((abs(lhs - rhs) / scale, q, qd, lhs, rhs))
    r, q, qd, lhs, rhs = max(res, key=lambda e: e[0])
    report.checks.append(PlausibilityCheck(
        "energy identity (eq. 10.49)", r <= rtol,
        (f"1/2 qd^T Mdot qd = qd^T V at all samples (largest relative residual {r:.2g})" if r <= rtol else
         f"1/2 qd^T Mdot qd = {lhs:.4g} but qd^T V = {rhs:.4g} at q = {_r(q)}, qd = {_r(qd)}: the velocity terms "
         "do work that no kinetic energy accounts for"), q, qd, r))

    # 4. conservative gravity
    try:
        model.potential_energy(base)
        has_p = True
    except NotImplementedError:
        has_p = False
    if has_p:
        res = []
        h = 1e-6
        for q, _ in states:
            grad = np.array([(model.potential_energy(q + h * e) - model.potential_energy(q - h * e)) / (2 * h)
                             for e in np.eye(n)])
            g = model.gravity(q)
            res.append((float(np.abs(grad - g).max()) / max(float(np.abs(g).max()), float(np.abs(grad).max()), 1.0),
                        q, g, grad))
        r, q, g, grad = max(res, key=lambda e: e[0])
        report.checks.append(PlausibilityCheck(
            "G = dP/dq", r <= 1e-6,
            (f"G is the gradient of the potential at all samples (residual {r:.2g})" if r <= 1e-6 else
             f"G = {_r(g)} but dP/dq = {_r(grad)} at q = {_r(q)}"), q, None, r))
    else:
        report.checks.append(PlausibilityCheck("G = dP/dq", None, "the model defines no potential energy"))

    # 5. dissipative friction
    work = [(float(qd @ model.friction(q, qd)), q, qd) for q, qd in states]
    p, q, qd = min(work, key=lambda e: e[0])
    ok = p >= -1e-12
    report.checks.append(PlausibilityCheck(
        "dissipative friction", ok,
        (f"qd . F >= 0 at all samples (least {p:.3g} W)" if ok else
         f"friction feeds energy in: qd . F = {p:.4g} < 0 at q = {_r(q)}, qd = {_r(qd)}"), q, qd, p))

    # 6. passivity along runs
    if not has_p or runs <= 0:
        report.checks.append(PlausibilityCheck("passivity", None, "needs a potential energy and runs > 0"))
    else:
        report.checks.append(_passivity(model, states, rng, runs, run_duration, rtol))
    return report


def _asym(model: Model, q: np.ndarray, qd: np.ndarray) -> float:
    m = model.mass_matrix(q, qd)
    return float(np.abs(m - m.T).max() / max(float(np.abs(m).max()), 1e-300))


def _passivity(model: Model, states: list, rng: np.random.Generator, runs: int, duration: float,
               rtol: float) -> PlausibilityCheck:
    """Integrate (q, qd, W) with W' = tau . qd under a smooth random torque; W - Delta E must be >= 0."""
    n = model.n
    h = 1e-3
    steps = int(round(duration / h))
    worst = (np.inf, None, None, 0.0, 0.0, 0.0)
    for r in range(runs):
        q, qd = (a.copy() for a in states[r % len(states)])
        amp = rng.uniform(-1.0, 1.0, (3, n)) * max(1.0, float(np.abs(model.gravity(q)).max()))
        freq = rng.uniform(0.2, 2.0, (3, n))

        def tau(t: float) -> np.ndarray:
            return (amp * np.sin(2 * np.pi * freq * t)).sum(axis=0)

        def rhs(t: float, x: np.ndarray) -> np.ndarray:
            qq, vv = x[:n], x[n:2 * n]
            u = tau(t)
            return np.concatenate([vv, model.forward_dynamics(qq, vv, u), [u @ vv]])

        x = np.concatenate([q, qd, [0.0]])
        e0 = model.total_energy(q, qd)
        q_start = q.copy()
        try:
            for k in range(steps):
                t = k * h
                k1 = rhs(t, x)
                k2 = rhs(t + h / 2, x + h / 2 * k1)
                k3 = rhs(t + h / 2, x + h / 2 * k2)
                k4 = rhs(t + h, x + h * k3)
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                if not np.all(np.isfinite(x)) or np.abs(x).max() > 1e6:
                    break
                de = model.total_energy(x[:n], x[n:2 * n]) - e0
                margin = x[-1] - de      # energy dissipated so far; must not go negative
                scale = max(abs(x[-1]), abs(de), abs(e0), 1e-12)
                if margin / scale < worst[0]:
                    worst = (margin / scale, q_start, x[:n].copy(), x[-1], de, t + h)
                if margin / scale < -rtol:
                    break        # the first violation of this run is the clearest counterexample
        except DynamicsError:
            continue
        if worst[0] < -rtol:
            break
    rel, q0, q1, w, de, t_fail = worst
    if q0 is None:
        return PlausibilityCheck("passivity", None, "no run could be completed inside the model's domain")
    ok = rel >= -rtol
    return PlausibilityCheck(
        "passivity", ok,
        (f"the actuators' work always covers the energy gained ({runs} runs, least margin {rel:.2g} of the energies)"
         if ok else
         f"energy from nowhere: in the first {t_fail:.3g} s of the run from q = {_r(q0)} the actuators did "
         f"{w:.4g} J of work but kinetic + potential energy changed by {de:.4g} J, so {de - w:.3g} J appeared "
         "that no actuator supplied"), q0, None, rel)
