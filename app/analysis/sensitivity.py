"""Sensitivity of the computed torque to the configuration (Exercises 10.8, 10.9) and the dual-rate question.

A dual-rate controller (Figs. 10.7, 10.15) holds the configuration-dependent
terms computed at q(t_u) while the arm moves on. With the servo command and
the velocity held fixed, the torque it computes differs from the fresh value
by about S (q - q(t_u)), where S = d tau / d Theta is the sensitivity of
the computed-torque value:

* joint (configuration-space) form, Fig. 10.7::

      tau = M(Theta) tau' + B(Theta)[qd qd] + C(Theta)[qd^2] + G(Theta) + F(qd)
      S[:, k] = dM/dq_k tau' + dV/dq_k + dG/dq_k

* Cartesian form, Fig. 10.15, with the task-space servo acceleration F'::

      tau = J^T (Mx F' + Vx + Gx) = M J^-1 (F' - Jdot qd) + V + G + F
      S[:, k] = dM/dq_k u - M J^-1 dJ/dq_k u - M J^-1 d(Jdot qd)/dq_k + dV/dq_k + dG/dq_k,
      u = J^-1 (F' - Jdot qd)

  where the J^-1 factors make S grow without bound near a singularity.

For the two-link arm of Section 6.7 both are given in closed form below; for
other models they are obtained by central differences.

The rule for the update rate
----------------------------
Between updates q drifts by qd times the model's age, so the torque error
is a sawtooth of slope S qd. Under computed torque a torque error acts like
a disturbance (eq. 10.20): E ~ Kp^-1 M^-1 delta_tau (eq. 10.21), and the fast
sawtooth is averaged by the slower servo loop to its mean, half its peak.
With model updates every T_h = 1/rate the ages run over 0 .. T_h - dt, so
the extra tracking error is about

    |delta E| ~ D (T_h - dt) / 2,   D = max over the path, joints of |M^-1 S qd|_j / kp_j,

and keeping it under a tolerance needs rate >= 1 / (dt + 2 tol / D), about
D / (2 tol): proportional to the joint speed (more, as S itself grows with
speed through tau' and the velocity terms) and inversely proportional to
the tolerance. :func:`slowest_model_rate` answers the same question by
simulation (bisection over the hold length) for comparison.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Optional

import numpy as np

from app.control.dual_rate import DualRateComputedTorque
from app.control.computed_torque import ComputedTorque
from app.arms.base import InputError, Model, as_vector
from app.arms.two_link import TwoLinkArm
from app.sim.simulator import simulate
from app.sim.trajectories import SinusoidTrajectory

__all__ = ["Form", "computed_torque_value", "computed_torque_sensitivity", "ModelRateResult",
           "dual_rate_deviation", "slowest_model_rate", "predicted_model_rate", "sinusoid_for_speed",
           "average_joint_speed"]

Form = Literal["joint", "cartesian"]


def computed_torque_value(model: Model, q: Any, qd: Any, accel: Any, form: Form = "joint") -> np.ndarray:
    """The computed torque with the servo acceleration held: joint form M tau' + V + G + F, or
    Cartesian form J^T (Mx F' + Vx + Gx) = M J^-1 (F' - Jdot qd) + V + G + F (eqs. 10.53-10.54)."""
    q, qd = as_vector(q, model.n, "q"), as_vector(qd, model.n, "qd")
    a = as_vector(accel, model.n, "accel")
    m = model.mass_matrix(q)
    rest = model.velocity_terms(q, qd) + model.gravity(q) + model.friction(q, qd)
    if form == "joint":
        return m @ a + rest
    if form == "cartesian":
        return m @ np.linalg.solve(model.jacobian(q), a - model.jdot_qd(q, qd)) + rest
    raise InputError(f"form must be 'joint' or 'cartesian', got {form!r}")


def _two_link_partials(arm: TwoLinkArm, q: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
    """d/dq_k of M, V, G, J and Jdot qd for the two-link arm; arrays indexed [k, ...]."""
    p = arm.params
    l1, l2, g = p.l1, p.l2, p.g
    m2 = p.m2 + p.payload_mass
    h = m2 * l1 * l2
    s1, c1, s2, c2 = math.sin(q[0]), math.cos(q[0]), math.sin(q[1]), math.cos(q[1])
    s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
    w1, w12 = qd[0], qd[0] + qd[1]
    z2 = np.zeros((2, 2))
    dm = np.array([z2, [[-2 * h * s2, -h * s2], [-h * s2, 0.0]]])
    dv = np.array([[0.0, 0.0], [-h * c2 * qd[1] * (qd[1] + 2 * qd[0]), h * c2 * qd[0] ** 2]])
    g12 = -m2 * l2 * g * s12
    dg = np.array([[g12 - (p.m1 + m2) * l1 * g * s1, g12], [g12, g12]])
    dj = np.array([[[-l1 * c1 - l2 * c12, -l2 * c12], [-l1 * s1 - l2 * s12, -l2 * s12]],
                   [[-l2 * c12, -l2 * c12], [-l2 * s12, -l2 * s12]]])
    djq = np.array([-(l1 * w1**2 * np.array([-s1, c1]) + l2 * w12**2 * np.array([-s12, c12])),
                    -(l2 * w12**2 * np.array([-s12, c12]))])
    return {"M": dm, "V": dv, "G": dg, "J": dj, "Jdq": djq}


def computed_torque_sensitivity(model: Model, q: Any, qd: Any, accel: Any, form: Form = "joint",
                                method: Literal["analytic", "central"] = "analytic") -> np.ndarray:
    """S = d tau / d Theta (n x n) of :func:`computed_torque_value`, qd and the servo acceleration held.

    Parameters
    ----------
    accel
        tau' (joint form) or F' (Cartesian form).
    method
        ``"analytic"`` (the closed forms of the module docstring; two-link arm
        only) or ``"central"`` (central differences, step 1e-6 rad, error ~1e-9
        relative; any model, Cartesian form needs an arm).
    """
    q, qd = as_vector(q, model.n, "q"), as_vector(qd, model.n, "qd")
    a = as_vector(accel, model.n, "accel")
    if form not in ("joint", "cartesian"):
        raise InputError(f"form must be 'joint' or 'cartesian', got {form!r}")
    if method == "central":
        n, h = model.n, 1e-6
        cols = []
        for k in range(n):
            dq = np.zeros(n)
            dq[k] = h
            cols.append((computed_torque_value(model, q + dq, qd, a, form)
                         - computed_torque_value(model, q - dq, qd, a, form)) / (2 * h))
        return np.column_stack(cols)
    if method != "analytic":
        raise InputError(f"method must be 'analytic' or 'central', got {method!r}")
    if not isinstance(model, TwoLinkArm):
        raise InputError(f"the analytic sensitivity is derived for the two-link arm only; use method='central' "
                         f"for {model.name!r}")
    d = _two_link_partials(model, q, qd)
    if form == "joint":
        return np.column_stack([d["M"][k] @ a + d["V"][k] + d["G"][k] for k in range(2)])
    m, j = model.mass_matrix(q), model.jacobian(q)
    u = np.linalg.solve(j, a - model.jdot_qd(q, qd))
    return np.column_stack([d["M"][k] @ u - m @ np.linalg.solve(j, d["J"][k] @ u)
                            - m @ np.linalg.solve(j, d["Jdq"][k]) + d["V"][k] + d["G"][k] for k in range(2)])


# -- the dual-rate question ----------------------------------------------------------------------------

def average_joint_speed(trajectory: Any, duration: float, samples: int = 2001) -> float:
    """Mean over time and joints of |qd_d| along a trajectory [rad/s]."""
    t = np.linspace(0.0, duration, samples)
    return float(np.mean(np.abs(trajectory.evaluate_many(t)[1])))


def sinusoid_for_speed(offset: Any, amplitude: Any, speed: float) -> SinusoidTrajectory:
    """q_d = offset + A sin(2 pi f t) with f chosen so that the average joint speed is ``speed``.

    The mean of |A 2 pi f cos(2 pi f t)| over a period is 4 |A| f, so
    f = speed / (4 mean_j |A_j|).
    """
    amp = np.atleast_1d(np.asarray(amplitude, dtype=float))
    if not (np.isfinite(speed) and speed > 0) or np.mean(np.abs(amp)) == 0:
        raise InputError(f"speed must be > 0 and the amplitude non-zero, got speed = {speed}, "
                         f"amplitude = {amp.tolist()}")
    f = speed / (4.0 * float(np.mean(np.abs(amp))))
    return SinusoidTrajectory(offset=list(np.atleast_1d(offset)), amplitude=amp.tolist(), frequency=f)


@dataclass
class ModelRateResult:
    """Outcome of :func:`slowest_model_rate`.

    ``rate`` = servo rate / ``hold_ticks`` is the slowest model update rate
    found whose extra tracking error ``deviation`` (max |E_dual - E_single|)
    stays within ``tolerance``; ``evaluated`` maps each hold length tried to
    its deviation.
    """

    rate: float
    hold_ticks: int
    deviation: float
    tolerance: float
    servo_rate: float
    evaluated: dict[int, float] = field(default_factory=dict)


def _run_error(plant: Model, controller: Any, trajectory: Any, duration: float, servo_rate: float) -> np.ndarray:
    q0, qd0, _ = trajectory.evaluate(0.0)
    res = simulate(plant, controller, trajectory, q0, qd0, duration, servo_rate)
    if not res.ok:
        raise RuntimeError(f"simulation failed: {res.message}")
    return res.error


def dual_rate_deviation(plant: Model, trajectory: Any, model_rate: float, *, duration: float,
                        servo_rate: float = 500.0, kp: float = 100.0, kv: float = 20.0,
                        reference: Optional[np.ndarray] = None) -> float:
    """max |E_dual - E_single| over a run started on the path (exact model, so E_single is sampling only)."""
    dt = 1.0 / servo_rate
    if reference is None:
        reference = _run_error(plant, ComputedTorque(plant, {"kp": kp, "kv": kv}, dt), trajectory, duration, servo_rate)
    dual = DualRateComputedTorque(plant, {"kp": kp, "kv": kv, "model_rate": model_rate}, dt)
    return float(np.abs(_run_error(plant, dual, trajectory, duration, servo_rate) - reference).max())


def slowest_model_rate(plant: Model, trajectory: Any, tolerance: float, *, duration: float,
                       servo_rate: float = 500.0, kp: float = 100.0, kv: float = 20.0,
                       max_hold: int = 256) -> ModelRateResult:
    """The slowest background update rate of dual-rate computed torque (Fig. 10.7) meeting a tolerance.

    Bisection over the hold length r (integer servo ticks, model_rate =
    servo_rate / r) on the deviation of :func:`dual_rate_deviation`, which
    grows with r. The plant is also the model (so the single-rate run shows
    only the sampling effect) and each run starts on the path.
    """
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise InputError(f"tolerance must be a positive angle in rad, got {tolerance}")
    dt = 1.0 / servo_rate
    ref = _run_error(plant, ComputedTorque(plant, {"kp": kp, "kv": kv}, dt), trajectory, duration, servo_rate)
    seen: dict[int, float] = {}

    def dev(r: int) -> float:
        if r not in seen:
            seen[r] = 0.0 if r == 1 else dual_rate_deviation(plant, trajectory, servo_rate / r, duration=duration,
                                                             servo_rate=servo_rate, kp=kp, kv=kv, reference=ref)
        return seen[r]

    lo, hi = 1, max_hold
    if dev(hi) <= tolerance:
        return ModelRateResult(servo_rate / hi, hi, dev(hi), tolerance, servo_rate, seen)
    while hi - lo > 1:            # invariant: dev(lo) <= tol < dev(hi)
        mid = (lo + hi) // 2
        if dev(mid) <= tolerance:
            lo = mid
        else:
            hi = mid
    return ModelRateResult(servo_rate / lo, lo, dev(lo), tolerance, servo_rate, seen)


def predicted_model_rate(model: Model, trajectory: Any, tolerance: float, *, duration: float,
                         servo_rate: float = 500.0, kp: Any = 100.0, samples: int = 401) -> float:
    """The update rate from the sensitivity rule of the module docstring: 1 / (dt + 2 tol / D).

    D = max over the path and joints of |M^-1 S qd_d|_j / kp_j, S the joint-form
    sensitivity along the desired path with tau' = qdd_d (central differences,
    so any model).
    """
    kp = np.broadcast_to(np.asarray(kp, dtype=float), (model.n,))
    t = np.linspace(0.0, duration, samples)
    q, qd, qdd = trajectory.evaluate_many(t)
    d = 0.0
    for qk, vk, ak in zip(q, qd, qdd):
        s = computed_torque_sensitivity(model, qk, vk, ak, "joint", method="central")
        d = max(d, float(np.max(np.abs(np.linalg.solve(model.mass_matrix(qk), s @ vk)) / kp)))
    return 1.0 / (1.0 / servo_rate + 2.0 * tolerance / d)
