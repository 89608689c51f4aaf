"""Check types of the design exercises 10.4, 10.5, 10.8 and 10.9 (registered in :mod:`app.grading.checks`).

* ``cartesian_model`` -- the blocks of the Cartesian decoupling controller of
  the two-link arm (Fig. 10.14): kinematics chi(Theta), Jacobian J, alpha =
  Mx(Theta) and beta = Vx + Gx (eq. 10.53) against the true arm at sampled
  states away from the singularities theta2 = 0, pi (where J^-1, hence Mx,
  does not exist);
* ``cartesian_critically_damped`` -- the true arm simulated under
  tau = J^T (alpha F' + beta), F' = chidd_d + Kv E_x_dot + Kp E_x
  (eq. 10.54) built from the student's blocks; the *Cartesian* error
  E_x = chi_d - chi(Theta), measured with the true kinematics, must follow
  the critically damped response at every configuration;
* ``sensitivity`` -- a student's d tau / d Theta of the computed torque
  (joint configuration-space form, Fig. 10.7, or Cartesian form, Fig. 10.15)
  against central differences of the trusted computed torque
  (:mod:`app.analysis.sensitivity`), with feedback naming the missing part;
* ``update_rate`` -- the student's model-update rate for the dual-rate
  controller, judged by dual-rate simulation: it must keep the extra
  tracking error within the tolerance and must not be wastefully high
  (a model ``factor`` times slower must still fail the tolerance);
* ``plausibility_answer`` -- "could these equations be a real system?":
  a choice and a numbered reason, backed by
  :func:`app.analysis.plausibility.check_plausibility`.

Student code is reached only through ``ctx.session``; every number that
decides the score comes from the trusted models and simulator.

This module is imported by :mod:`app.grading.checks` while that module is
still being initialised (its ``CheckSpec`` union needs these specs), so only
names defined above that point are imported from it directly; its helpers
are reached through the module object at run time.
"""

from __future__ import annotations

import math
import time
from functools import lru_cache
from typing import Any, Literal, Optional

import numpy as np
from pydantic import Field, field_validator

import app.grading.check_base as _checks
from app.analysis.plausibility import check_plausibility
from app.analysis.sensitivity import computed_torque_sensitivity, sinusoid_for_speed
from app.control.base import ControllerParams, servo_law
from app.control.cartesian_base import CartesianController
from app.control.cartesian_decoupling import CartesianDecoupling, DualRateCartesianDecoupling
from app.control.computed_torque import ComputedTorque
from app.control.dual_rate import DualRateComputedTorque
from app.dynamics import get_model
from app.arms.base import Model
from app.grading.check_base import Range, RunCase, _Check, _Spec
from app.grading.expr import Term, diagnose_terms
from app.grading.references import simulate_trusted
from app.grading.report import CheckResult
from app.grading.runner import Session, StudentTimeout
from app.sim.scenario import simulate_auto
from app.sim.simulator import SimResult

__all__ = ["CartesianModelCheck", "CartesianDampedCheck", "SensitivityCheck", "RateCase", "UpdateRateCheck",
           "PlausibilityAnswerCheck", "DESIGN_CHECK_TYPES", "StudentCartesian", "dual_rate_extra_error"]

_ARM_ARGS = ("m1", "m2", "l1", "l2", "g")
#: the names of the tests of :func:`app.analysis.plausibility.check_plausibility`, in its order
PLAUSIBILITY_TESTS = ("symmetric M", "positive definite M", "energy identity (eq. 10.49)", "G = dP/dq",
                      "dissipative friction", "passivity")
_STATE = ("theta1", "theta2", "thd1", "thd2")


# -- specs ------------------------------------------------------------------------------------------
class CartesianModelCheck(_Check):
    """kinematics, jacobian, alpha = Mx and beta = Vx + Gx (eq. 10.53) of the two-link arm at sampled states."""

    type: Literal["cartesian_model"]
    params: dict[str, float] = Field(default_factory=dict, description="arm parameters over the exercise's")
    ranges: dict[str, Range] = Field(description="sampling interval of theta1, theta2, thd1, thd2")
    min_sin_theta2: float = Field(0.25, ge=0, lt=1,
                                  description="keep |sin theta2| above this: J is singular at theta2 = 0, pi")
    samples: int = Field(10, ge=1, le=200)
    rtol: float = 1e-6
    atol: float = 1e-9

    def uses(self) -> list[str]:
        return ["kinematics", "jacobian", "alpha", "beta"]


class CartesianDampedCheck(_Check):
    """Simulate the arm under the student's Cartesian blocks; E_x(t) must be critically damped (k_CL)."""

    type: Literal["cartesian_critically_damped"]
    k_cl: float = Field(gt=0)
    params: dict[str, Any] = Field(default_factory=dict)
    cases: list[RunCase] = Field(min_length=1)
    min_sin_theta2: float = Field(0.2, ge=0, lt=1, description="a case whose run comes nearer a singularity "
                                                                "than this is an instructor error")
    tol_abs: float = Field(gt=0, description="allowed |E_x - E_expected| on top of tol_rel * max|E_expected| [m]")
    tol_rel: float = Field(0.0, ge=0)

    def uses(self) -> list[str]:
        return ["kinematics", "jacobian", "alpha", "beta", "gains"]


class SensitivityCheck(_Check):
    """The student's S = d tau / d Theta (tau' or F' and Theta-dot held) against central differences."""

    type: Literal["sensitivity"]
    form: Literal["joint", "cartesian"] = "joint"
    function: str = "sensitivity"
    params: dict[str, float] = Field(default_factory=dict, description="arm parameters over the exercise's")
    ranges: dict[str, Range] = Field(description="sampling interval of theta1, theta2, thd1, thd2, acc1, acc2")
    min_sin_theta2: float = Field(0.0, ge=0, lt=1)
    samples: int = Field(8, ge=1, le=200)
    rtol: float = Field(1e-5, description="relative to the largest entry of the true S at the state")
    atol: float = 1e-6

    def uses(self) -> list[str]:
        return [self.function]


class RateCase(_Spec):
    speed: float = Field(gt=0, le=10, description="average joint speed of the path [rad/s]")
    tolerance: float = Field(gt=0, description="allowed extra tracking error [rad, or m in Cartesian form]")


class UpdateRateCheck(_Check):
    """The student's background model rate, judged by dual-rate simulation (Figs. 10.7, 10.15)."""

    type: Literal["update_rate"]
    form: Literal["joint", "cartesian"] = "joint"
    function: str = "update_rate"
    args: list[Literal["speed", "tolerance"]] = Field(
        default_factory=lambda: ["speed", "tolerance"], min_length=1,
        description="what the student's function is called with, of each case (one student's tolerance: speed)")
    params: dict[str, float] = Field(default_factory=dict)
    offset: list[float] = Field(min_length=2, max_length=2, description="centre of the sinusoidal path [rad]")
    amplitude: list[float] = Field(min_length=2, max_length=2, description="amplitudes of the path [rad]")
    servo_rate: float = Field(500.0, gt=0, le=5000)
    kp: float = Field(100.0, gt=0)
    kv: float = Field(20.0, gt=0)
    factor: float = Field(4.0, gt=1, description="a rate this many times lower must fail the tolerance")
    cases: list[RateCase] = Field(min_length=1)
    all_cases: bool = Field(False, description="points only if every case is right: for cases spread so widely "
                                               "that only a rate that follows speed and tolerance meets them all")

    def uses(self) -> list[str]:
        return [self.function]


class PlausibilityAnswerCheck(_Check):
    """"Could these equations be a real system?": a choice (non-zero = yes) and a reason number.

    ``reasons`` maps each reason number on the page to the plausibility test
    it asserts fails (``"no:<test name>"``) or to ``"yes"`` (a reason for a
    real system). The right choice and the acceptable reasons are decided by
    :func:`check_plausibility` on the exercise's model at every parameter set
    of ``param_sets``: a "no" reason is accepted only if its test fails at all
    of them (a reason that holds only for some parameter values is not why
    the equations cannot be real).
    """

    type: Literal["plausibility_answer"]
    choice_function: str = "is_real_system"
    reason_function: str = "reason"
    reasons: dict[str, str] = Field(description="reason number -> 'yes' or 'no:<plausibility test name>'")
    param_sets: list[dict[str, float]] = Field(default_factory=lambda: [{}], min_length=1)
    choice_share: float = Field(0.4, ge=0, le=1, description="share of the points for the right choice")

    @field_validator("reasons")
    @classmethod
    def _known_tests(cls, v: dict[str, str]) -> dict[str, str]:
        for key, claim in v.items():
            if claim != "yes" and not (claim.startswith("no:") and claim[3:] in PLAUSIBILITY_TESTS):
                raise ValueError(f"reason {key}: {claim!r} must be 'yes' or 'no:<test>' with a test of "
                                 f"app.analysis.plausibility: {', '.join(PLAUSIBILITY_TESTS)}")
        return v

    def uses(self) -> list[str]:
        return [self.choice_function, self.reason_function]


# -- shared helpers -----------------------------------------------------------------------------------
def _arm(ctx: Any, extra: dict[str, Any]) -> tuple[Model, dict[str, Any]]:
    params = {**ctx.exercise.meta.params, **extra}
    return get_model(ctx.exercise.meta.model, params), params


def _arm_args(params: dict[str, Any]) -> list[float]:
    return [float(params[k]) for k in _ARM_ARGS]


def _states(ranges: dict[str, Range], names: tuple[str, ...], n: int, rng: np.random.Generator,
            min_sin: float) -> np.ndarray:
    """n rows of the named variables drawn uniformly, |sin theta2| >= min_sin (column 1 is theta2)."""
    missing = [k for k in names if k not in ranges]
    if missing:
        raise ValueError(f"ranges lacks {missing}")
    rows: list[np.ndarray] = []
    for _ in range(200):
        draw = np.column_stack([rng.uniform(*ranges[k], size=4 * n) for k in names])
        rows.extend(draw[np.abs(np.sin(draw[:, 1])) >= min_sin])
        if len(rows) >= n:
            return np.array(rows[:n])
    raise ValueError("the ranges leave no state with |sin theta2| >= min_sin_theta2")


def _vec(x: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.3g}" for v in np.asarray(x).reshape(-1)) + ")"


def _close(got: np.ndarray, want: np.ndarray, rtol: float, atol: float) -> bool:
    return bool(np.max(np.abs(got - want)) <= atol + rtol * max(float(np.max(np.abs(want))), 1.0))


def _result(check: _Check, share: float, message: str, plot: dict | None = None, **details: Any) -> CheckResult:
    return CheckResult(check.name, check.type, round(check.points * share, 6), check.points, share >= 1.0 - 1e-12,
                       message, check.visibility, plot, details=details)


# -- cartesian_model -----------------------------------------------------------------------------------
def _cartesian_truth(arm: Model, q: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
    """The blocks of Fig. 10.14 from the trusted arm: chi, J, Mx, Vx + Gx and their plausible slips."""
    j = arm.jacobian(q)
    ji = np.linalg.inv(j)
    m = arm.mass_matrix(q)
    v, g = arm.velocity_terms(q, qd), arm.gravity(q)
    jdq = arm.jdot_qd(q, qd)
    return {"chi": arm.tool_pose(q), "J": j, "Mx": ji.T @ m @ ji, "M": m, "JtMJ": j.T @ m @ j, "MJi": m @ ji,
            "beta": ji.T @ (v - m @ (ji @ jdq)) + ji.T @ g,
            # pieces of beta (for naming a missing or wrong term)
            "Gx": ji.T @ g, "JitV": ji.T @ v, "JdotPart": -ji.T @ m @ ji @ jdq}


def _run_cartesian_model(check: CartesianModelCheck, ctx: Any) -> CheckResult:
    arm, params = _arm(ctx, check.params)
    xs = _states(check.ranges, _STATE, check.samples, ctx.rng, check.min_sin_theta2)
    args = _arm_args(params)
    lengths = [float(params["l1"]), float(params["l2"])]
    got: dict[str, list[np.ndarray]] = {"kinematics": [], "jacobian": [], "alpha": [], "beta": []}
    truth: list[dict[str, np.ndarray]] = []
    for row in xs:
        q, qd = row[:2], row[2:]
        k, jac = ctx.session.call_many(["kinematics", "jacobian"], q, *lengths, expect_shapes=[(2,), (2, 2)],
                                       timeout=ctx.left())
        a, b = ctx.session.call_many(["alpha", "beta"], q, qd, *args, expect_shapes=[(2, 2), (2,)],
                                     timeout=ctx.left())
        for name, val in zip(("kinematics", "jacobian", "alpha", "beta"), (k, jac, a, b)):
            got[name].append(val)
        truth.append(_cartesian_truth(arm, q, qd))
    key = {"kinematics": "chi", "jacobian": "J", "alpha": "Mx", "beta": "beta"}
    model_name = {"kinematics": "tool position (x, y) of the forward kinematics",
                  "jacobian": "Jacobian J (d chi / d Theta)", "alpha": "Cartesian mass matrix Mx = J^-T M J^-1",
                  "beta": "Vx + Gx = J^-T (V - M J^-1 Jdot Thetadot) + J^-T G"}
    share, notes = 0.0, []
    for name in ("kinematics", "jacobian", "alpha", "beta"):
        bad = [i for i in range(len(xs)) if not _close(got[name][i], truth[i][key[name]], check.rtol, check.atol)]
        if not bad:
            share += 0.25
            continue
        i = bad[0]
        g_i, t_i = got[name][i], truth[i][key[name]]
        hint = _cartesian_hint(name, got[name], truth, check)
        where = ", ".join(f"{k} = {v:.4g}" for k, v in zip(_STATE, xs[i]))
        notes.append(f"{name}: {hint + '; ' if hint else ''}at {where} you give {_vec(g_i)}, the arm's "
                     f"{model_name[name]} is {_vec(t_i)} ({len(bad)} of {len(xs)} sampled states differ)")
    domain = ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in check.ranges.items())
    domain += f", |sin theta2| >= {check.min_sin_theta2:g} (away from the singularities)"
    msg = (f"kinematics, J, alpha = Mx and beta = Vx + Gx match the arm at {len(xs)} states ({domain})."
           if not notes else "\n".join(notes))
    return _result(check, share, msg, domain=domain, samples=len(xs))


def _cartesian_hint(name: str, got: list[np.ndarray], truth: list[dict[str, np.ndarray]],
                    check: CartesianModelCheck) -> str:
    """Name the slip when every sample fits one (transposed J, joint-space M, a missing part of beta ...)."""
    def all_match(key: str, f=lambda x: x) -> bool:
        return all(_close(g, f(t[key]), check.rtol, check.atol) for g, t in zip(got, truth))

    if name == "jacobian" and all_match("J", lambda x: x.T):
        return "this is J transposed: row i of J holds d chi_i / d theta_1, d chi_i / d theta_2"
    if name == "kinematics" and all_match("chi", lambda x: x[::-1]):
        return "x and y are swapped: chi = (x, y)"
    if name == "alpha":
        for key, text in (("M", "this is the joint-space mass matrix M; the Cartesian one is Mx = J^-T M J^-1"),
                          ("JtMJ", "this is J^T M J; the Cartesian mass matrix maps the other way: J^-T M J^-1"),
                          ("MJi", "this is M J^-1; Mx = J^-T M J^-1 needs J^-T on the left too")):
            if all_match(key):
                return text
        if all(_close(g, np.eye(2), check.rtol, check.atol) for g in got):
            return "alpha = I leaves the arm's inertia uncancelled (an error-driven Cartesian law is not decoupled)"
    if name == "beta":
        diff = np.concatenate([g - t["beta"] for g, t in zip(got, truth)])
        basis = np.column_stack([np.concatenate([t[k] for t in truth]) for k in ("Gx", "JitV", "JdotPart")])
        terms = [Term("Gx = J^-T G (gravity)", ""), Term("J^-T V (the joint velocity terms)", ""),
                 Term("-J^-T M J^-1 Jdot Thetadot (the Jdot part of Vx)", "")]
        scale = float(max(np.max(np.abs(t["beta"])) for t in truth)) + 1.0
        notes = diagnose_terms(diff, basis, terms, "beta", scale)
        if notes:
            return "; ".join(notes)
    return ""


# -- the student's Cartesian controller and cartesian_critically_damped --------------------------------
class _NoParams(ControllerParams):
    """The student's blocks bring their own gains."""


class StudentCartesian(CartesianController):
    """tau = J^T (alpha F' + beta), F' = chidd_d + Kv E_x_dot + Kp E_x (Fig. 10.14, eq. 10.54).

    chi(Theta), J, alpha and beta come from the student's session; the
    desired Cartesian path comes from the trusted side (the trajectory's own
    table, or the true kinematics of the joint desired values). Signals:
    ``task_error`` and ``task_error_dot`` computed with the TRUE kinematics,
    so a wrong student kinematics cannot hide its own error.
    """

    name = "student_cartesian"
    description = "Cartesian decoupling built from a submission's kinematics, jacobian, alpha, beta (Fig. 10.14)"
    Params = _NoParams

    def __init__(self, model: Model, session: Session, deadline: float, kp: np.ndarray, kv: np.ndarray,
                 arm_args: list[float], dt: float = 1e-3, call_timeout: float = 2.0):
        self.session, self.deadline, self.call_timeout = session, deadline, call_timeout
        self.kp, self.kv = np.asarray(kp, dtype=float), np.asarray(kv, dtype=float)
        self.arm_args = [float(a) for a in arm_args]
        super().__init__(model, None, dt)

    def _left(self) -> float:
        left = min(self.call_timeout, self.deadline - time.monotonic())
        if left <= 0:
            raise StudentTimeout("the check's time limit ran out during the simulation (your functions are too "
                                 "slow, or loop)")
        return left

    def compute(self, t: float, q: np.ndarray, qd: np.ndarray,
                q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> np.ndarray:
        chi_d, chid_d, chidd_d = self.desired_task(t, q_d, qd_d, qdd_d)
        m1, m2, l1, l2, g = self.arm_args
        chi, jac = self.session.call_many(["kinematics", "jacobian"], q, l1, l2, expect_shapes=[(2,), (2, 2)],
                                          timeout=self._left())
        alpha, beta = self.session.call_many(["alpha", "beta"], q, qd, *self.arm_args,
                                             expect_shapes=[(2, 2), (2,)], timeout=self._left())
        f_p = servo_law(chidd_d, chi_d - chi, chid_d - jac @ qd, self.kp, self.kv)   # servo law, eq. 10.10
        true_j = self.model.jacobian(q)
        self._signals = {"task_error": chi_d - self.model.tool_pose(q), "task_error_dot": chid_d - true_j @ qd,
                         "sin_theta2": np.array([math.sin(q[1])])}
        return jac.T @ (alpha @ f_p + beta)                                          # eq. 10.54


def _trajectory_doc(spec: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    doc = dict(spec)
    if doc.get("type") == "cartesian":      # the conversion must use the arm's own link lengths
        doc.setdefault("l1", float(params["l1"]))
        doc.setdefault("l2", float(params["l2"]))
    return doc


def _run_cartesian_damped(check: CartesianDampedCheck, ctx: Any) -> CheckResult:
    kp, kv = _checks._student_gains(ctx, [], 2)
    w = math.sqrt(check.k_cl)
    passed, notes, plot, first, devs, nearest = 0, [], None, None, [], []
    for k, case in enumerate(check.cases):
        label = _checks._case_label(case, k)
        plant, params = _arm(ctx, {**check.params, **case.params})
        ctrl = StudentCartesian(plant, ctx.session, ctx.deadline, kp, kv, _arm_args(params),
                                call_timeout=ctx.call_timeout)
        res = simulate_trusted(ctx.exercise.meta.model, params, {"name": "partitioned"},
                                 _trajectory_doc(case.trajectory, params), q0=case.q0, qd0=case.qd0,
                                 duration=case.duration, disturbance=case.disturbance, controller_obj=ctrl)
        stop = _checks._run_failed(res)
        if stop:
            notes.append(f"{label}: {stop}")
            continue
        e, ed = res.signals["task_error"], res.signals["task_error_dot"]
        t = res.t[:len(e)]
        near = float(np.min(np.abs(res.signals["sin_theta2"])))
        # The cases are chosen so that the reference run keeps |sin theta2| >= min_sin_theta2; a run that
        # comes nearer has left the critically damped path, and the message says where it went.
        near_note = (f"; the arm came near a singular configuration (|sin theta2| = {near:.2g})"
                     if near < check.min_sin_theta2 else "")
        expect = _checks.expected_critically_damped(t, e[0], ed[0], w)
        if first is None:
            first = (label, t, e, expect)
        dev = np.abs(e - expect)
        tol = check.tol_abs + check.tol_rel * float(np.max(np.abs(expect)))
        worst = float(dev.max())
        devs.append(worst)
        nearest.append(near)
        over = _checks._overshoot(e, e[0])
        kt, j = np.unravel_index(int(np.argmax(dev)), dev.shape)
        comp = "xy"[j]
        if worst <= tol:
            passed += 1
            notes.append(f"{label}: E_x(t) follows the critically damped response within {worst:.2g} m "
                         f"(tolerance {tol:.2g} m)")
        else:
            notes.append(f"{label}: the Cartesian error in {comp} leaves the critically damped response "
                         f"(w = sqrt(k_CL) = {w:.4g} 1/s): at t = {t[kt]:.3f} s E_{comp} = {e[kt, j]:.4g} m, expected "
                         f"{expect[kt, j]:.4g} m (deviation {worst:.3g} > tolerance {tol:.2g})"
                         + (f"; it overshoots by {100 * over.max():.3g} % of the initial error" if over.max() > 0.01
                            else "") + near_note)
            if plot is None:
                plot = _cart_plot(f"{check.name}: {label}", t, e, expect)
    if plot is None and first is not None:
        plot = _cart_plot(f"{check.name}: {first[0]}", first[1], first[2], first[3])
    share = passed / len(check.cases)
    return _result(check, share, "\n".join(notes), plot, max_deviation=devs, tol_abs=check.tol_abs,
                   tol_rel=check.tol_rel, min_abs_sin_theta2=nearest)


def _cart_plot(title: str, t: np.ndarray, e: np.ndarray, expect: np.ndarray) -> dict[str, Any]:
    idx = _checks._decimate(len(t))
    series = {}
    for j, c in enumerate("xy"):
        series[f"your error E_{c}"] = e[idx, j].tolist()
        series[f"critically damped E_{c}"] = expect[idx, j].tolist()
    return {"title": title, "x_label": "t [s]", "y_label": "Cartesian error E_x = chi_d - chi [m]",
            "t": t[idx].tolist(), "series": series}


# -- sensitivity -----------------------------------------------------------------------------------------
def _pieces(arm: Model, q: np.ndarray, qd: np.ndarray, a: np.ndarray, form: str) -> dict[str, np.ndarray]:
    """The parts of S whose sum it is, each by central differences (for naming a missing part).

    Joint form: dM/dTheta tau', dV/dTheta, dG/dTheta. Cartesian form, tau = M u + V + G with
    u = J^-1 (F' - Jdot thd): dM/dTheta u, M dJ^-1/dTheta (F' - Jdot thd), -M J^-1 d(Jdot thd)/dTheta,
    dV/dTheta, dG/dTheta -- each with everything else held at the state.
    """
    m0 = arm.mass_matrix(q)
    if form == "joint":
        parts = {"M": lambda qq: arm.mass_matrix(qq) @ a}
    else:
        w0 = a - arm.jdot_qd(q, qd)
        u0 = np.linalg.solve(arm.jacobian(q), w0)
        j0 = arm.jacobian(q)
        parts = {"M": lambda qq: arm.mass_matrix(qq) @ u0,
                 "Jinv": lambda qq: m0 @ np.linalg.solve(arm.jacobian(qq), w0),
                 "Jdot": lambda qq: -m0 @ np.linalg.solve(j0, arm.jdot_qd(qq, qd))}
    parts["V"] = lambda qq: arm.velocity_terms(qq, qd)
    parts["G"] = lambda qq: arm.gravity(qq)
    h = 1e-6
    out = {}
    for key, f in parts.items():
        cols = []
        for k in range(2):
            dq = np.zeros(2)
            dq[k] = h
            cols.append((f(q + dq) - f(q - dq)) / (2 * h))
        out[key] = np.column_stack(cols)
    return out


_PIECE_NAMES = {
    "joint": {"M": "dM/dTheta tau' (the inertia part)", "V": "dV/dTheta (the velocity terms)",
              "G": "dG/dTheta (gravity)"},
    "cartesian": {"M": "dM/dTheta u (the change of M; u = J^-1 (F' - Jdot Thetadot))",
                  "Jinv": "-M J^-1 dJ/dTheta u (the change of J^-1)",
                  "Jdot": "-M J^-1 d(Jdot Thetadot)/dTheta (the change of Jdot Thetadot)",
                  "V": "dV/dTheta (the velocity terms)", "G": "dG/dTheta (gravity)"},
}


def _run_sensitivity(check: SensitivityCheck, ctx: Any) -> CheckResult:
    arm, params = _arm(ctx, check.params)
    names = _STATE + ("acc1", "acc2")
    xs = _states(check.ranges, names, check.samples, ctx.rng, check.min_sin_theta2)
    args = _arm_args(params)
    got, truth, pieces, joint_form = [], [], [], []
    for row in xs:
        q, qd, a = row[:2], row[2:4], row[4:]
        s = ctx.session.call(check.function, q, qd, a, *args, expect_shape=(2, 2), timeout=ctx.left())
        got.append(s)
        truth.append(computed_torque_sensitivity(arm, q, qd, a, check.form, method="central"))
        pieces.append(_pieces(arm, q, qd, a, check.form))
        if check.form == "cartesian":
            joint_form.append(computed_torque_sensitivity(arm, q, qd, a, "joint", method="central"))
    # central differences are good to ~1e-8 relative: the tolerance is about the student's rounding only
    bad = [i for i in range(len(xs)) if not _close(got[i], truth[i], check.rtol, check.atol)]
    what = "tau' (the servo acceleration)" if check.form == "joint" else "F' (the Cartesian servo acceleration)"
    if not bad:
        return _result(check, 1.0, f"d tau / d Theta matches numerical differentiation of the computed torque "
                                   f"at {len(xs)} states (Thetadot and {what} held).", samples=len(xs))
    hint = _sensitivity_hint(check, got, truth, pieces, joint_form)
    i = bad[0]
    where = ", ".join(f"{k} = {v:.4g}" for k, v in zip(names, xs[i]))
    col = int(np.argmax(np.abs(got[i] - truth[i]).max(axis=0)))
    msg = (f"{hint + ': ' if hint else ''}at {where} your S = {_vec(got[i])} (row by row), numerical "
           f"differentiation gives {_vec(truth[i])}; column {col + 1} (d tau / d theta_{col + 1}) differs most "
           f"({len(bad)} of {len(xs)} states differ)")
    return _result(check, 0.0, msg, samples=len(xs))


def _sensitivity_hint(check: SensitivityCheck, got: list, truth: list, pieces: list, joint_form: list) -> str:
    def all_match(f) -> bool:
        return all(_close(g, f(i), check.rtol, check.atol) for i, g in enumerate(got))

    if all_match(lambda i: truth[i].T):
        return "your matrix is transposed: S[i, k] = d tau_i / d theta_k (column k belongs to theta_k)"
    if all_match(lambda i: -truth[i]):
        return "the sign is wrong everywhere"
    if joint_form and all_match(lambda i: joint_form[i]):
        return ("this is the joint-form sensitivity d/dTheta (M F' + V + G); in Cartesian form F' is an "
                "acceleration of the tool: tau = J^T (Mx F' + Vx + Gx) = M J^-1 (F' - Jdot Thetadot) + V + G")
    keys = list(_PIECE_NAMES[check.form])
    diff = np.concatenate([(g - t).reshape(-1) for g, t in zip(got, truth)])
    basis = np.column_stack([np.concatenate([p[k].reshape(-1) for p in pieces]) for k in keys])
    scale = float(max(np.max(np.abs(t)) for t in truth)) + 1.0
    notes = diagnose_terms(diff, basis, [Term(_PIECE_NAMES[check.form][k], "") for k in keys], "S", scale)
    return "; ".join(notes) if notes else ""


# -- update_rate -----------------------------------------------------------------------------------------
def _key_params(params: dict[str, Any]) -> tuple:
    return tuple(sorted((k, float(v)) for k, v in params.items() if isinstance(v, (int, float))))


@lru_cache(maxsize=128)
def _rate_run(form: str, model: str, params: tuple, offset: tuple, amplitude: tuple, speed: float,
              servo_rate: float, kp: float, kv: float, model_rate: Optional[float]) -> np.ndarray:
    """The tracking error of one run (joint E [rad] or Cartesian E_x [m]); single rate if model_rate is None.

    Deterministic, so cached: grading many submissions simulates each reference once.
    """
    plant = get_model(model, dict(params))
    traj = sinusoid_for_speed(list(offset), list(amplitude), speed)
    duration = 1.0 / float(traj.frequency[0])            # one period of the path: "normal operation"
    dt = 1.0 / servo_rate
    gains = {"kp": kp, "kv": kv}
    if form == "joint":
        ctrl = (ComputedTorque(plant, gains, dt) if model_rate is None
                else DualRateComputedTorque(plant, {**gains, "model_rate": model_rate}, dt))
    else:
        ctrl = (CartesianDecoupling(plant, gains, dt) if model_rate is None
                else DualRateCartesianDecoupling(plant, {**gains, "model_rate": model_rate}, dt))
    q0, qd0, _ = traj.evaluate(0.0)
    res: SimResult = simulate_auto(plant, ctrl, traj, q0, qd0, duration, servo_rate)  # compiled when ready
    if not res.ok:
        raise RuntimeError(f"dual-rate reference run failed: {res.message}")
    e = res.error if form == "joint" else res.signals["task_error"]
    e.setflags(write=False)
    return e


def dual_rate_extra_error(form: str, model: str, params: dict[str, Any], offset: list[float],
                          amplitude: list[float], speed: float, model_rate: float, *, servo_rate: float = 500.0,
                          kp: float = 100.0, kv: float = 20.0) -> float:
    """max |E_dual - E_single| over one period of the sinusoidal path of average joint speed ``speed``.

    Joint form (Fig. 10.7): dual-rate computed torque, E in rad. Cartesian form
    (Fig. 10.15): dual-rate Cartesian decoupling, E_x in m. The plant is also
    the model, so the single-rate run shows only the sampling effect.
    """
    return float(np.max(_extra_error_series(form, model, params, offset, amplitude, speed, model_rate,
                                            servo_rate, kp, kv)))


def _extra_error_series(form: str, model: str, params: dict[str, Any], offset: list[float], amplitude: list[float],
                        speed: float, model_rate: float, servo_rate: float, kp: float, kv: float) -> np.ndarray:
    """max over the components of |E_dual - E_single| at each servo tick."""
    key = (form, model, _key_params(params), tuple(offset), tuple(amplitude), float(speed), float(servo_rate),
           float(kp), float(kv))
    return np.max(np.abs(_rate_run(*key, float(model_rate)) - _rate_run(*key, None)), axis=1)


def _rate_plot(check: "UpdateRateCheck", ctx: Any, params: dict[str, Any], case: "RateCase", rate: float,
               unit: str) -> dict[str, Any]:
    """The extra error over the period at the student's rate and at rate / factor, with the tolerance."""
    def series(r: float) -> np.ndarray:
        return _extra_error_series(check.form, ctx.exercise.meta.model, params, check.offset, check.amplitude,
                                   case.speed, r, check.servo_rate, check.kp, check.kv)

    mine, slower = series(rate), series(rate / check.factor)
    idx = _checks._decimate(len(mine), 300)
    t = np.arange(len(mine)) / check.servo_rate
    return {"title": f"{check.name}: speed {case.speed:g} rad/s, tolerance {case.tolerance:g} {unit}",
            "x_label": "t [s]", "y_label": f"extra tracking error |E_dual - E_single| [{unit}]",
            "t": t[idx].tolist(),
            "series": {f"your rate ({rate:.4g} Hz)": mine[idx].tolist(),
                       f"{check.factor:g} times slower ({rate / check.factor:.4g} Hz)": slower[idx].tolist(),
                       "tolerance": [case.tolerance] * len(idx)}}


def _run_update_rate(check: UpdateRateCheck, ctx: Any) -> CheckResult:
    _, params = _arm(ctx, check.params)
    unit = "rad" if check.form == "joint" else "m"
    passed, notes, details, plot = 0, [], [], None
    for case in check.cases:
        rate = float(ctx.session.call(check.function, *[getattr(case, a) for a in check.args], expect_shape=(),
                                      timeout=ctx.left()))
        head = f"speed {case.speed:g} rad/s, tolerance {case.tolerance:g} {unit}: you chose {rate:.4g} Hz"
        if not (0 < rate <= check.servo_rate * (1 + 1e-12)):
            notes.append(f"{head}, but the model can only be updated at a rate in (0, {check.servo_rate:g}] Hz "
                         "(at most once per servo tick)")
            details.append({"rate": rate})
            continue

        def dev(r: float) -> float:
            return dual_rate_extra_error(check.form, ctx.exercise.meta.model, params, check.offset,
                                         check.amplitude, case.speed, r, servo_rate=check.servo_rate,
                                         kp=check.kp, kv=check.kv)

        d = dev(rate)
        if plot is None or d > case.tolerance:   # show the first case, or the first that fails
            if plot is None or plot.get("_ok", True):
                plot = {**_rate_plot(check, ctx, params, case, rate, unit), "_ok": d <= case.tolerance}
        if d > case.tolerance:
            notes.append(f"{head}; with it the extra tracking error reaches {d:.3g} {unit} > {case.tolerance:g} "
                         f"{unit}: update the model more often")
            details.append({"rate": rate, "deviation": d})
            continue
        slower = rate / check.factor
        d_slow = dev(slower)
        details.append({"rate": rate, "deviation": d, "deviation_slower": d_slow})
        if d_slow <= case.tolerance:
            notes.append(f"{head}; it meets the tolerance (extra error {d:.3g} {unit}), but so does a model "
                         f"{check.factor:g} times slower ({slower:.4g} Hz: {d_slow:.3g} {unit}): your rate is "
                         "wastefully high")
            continue
        passed += 1
        notes.append(f"{head}: extra error {d:.3g} {unit} <= {case.tolerance:g} {unit}, and {check.factor:g} times "
                     f"slower ({slower:.4g} Hz) would not do ({d_slow:.3g} {unit})")
    if plot is not None:
        plot.pop("_ok", None)
    share = passed / len(check.cases)
    if check.all_cases and passed < len(check.cases):
        share = 0.0
        notes.insert(0, _rate_dependence(check, [d.get("rate", math.nan) for d in details]))
    return _result(check, share, "\n".join(notes), plot, cases=details)


def _rate_dependence(check: UpdateRateCheck, rates: list[float]) -> str:
    """Name what the student's rate ignores: the speed, the tolerance or both (cases must vary them)."""
    speeds = [c.speed for c in check.cases]
    tols = [c.tolerance for c in check.cases]

    def ignores(var: list[float], other: list[float]) -> bool:
        pairs = [(i, j) for i in range(len(var)) for j in range(i) if other[i] == other[j] and var[i] != var[j]]
        return bool(pairs) and all(math.isclose(rates[i], rates[j], rel_tol=1e-9) for i, j in pairs)

    if len(set(rates)) == 1:
        why = "your rate is the same for every speed" + (" and tolerance" if len(set(tols)) > 1 else "")
    elif ignores(tols, speeds):
        why = "your rate does not change with the tolerance"
    elif ignores(speeds, tols):
        why = "your rate does not change with the speed"
    else:
        why = "your rate does not follow the speed and the tolerance closely enough"
    grows = ("grows with the speed and falls as the tolerance widens" if len(set(tols)) > 1
             else f"grows with the speed (at your tolerance of {tols[0]:g})")
    return (f"{why}: the rate needed {grows}, over a range wider than the factor {check.factor:g} this check "
            "allows, so no points here until every case is met")


# -- plausibility_answer ----------------------------------------------------------------------------------
@lru_cache(maxsize=32)
def _plausibility(model: str, params: tuple) -> tuple[bool, frozenset[str], str]:
    report = check_plausibility(get_model(model, dict(params)), samples=100, runs=2, seed=0)
    return report.plausible, frozenset(report.failed), report.summary()


def _run_plausibility_answer(check: PlausibilityAnswerCheck, ctx: Any) -> CheckResult:
    verdicts = [_plausibility(ctx.exercise.meta.model, _key_params({**ctx.exercise.meta.params, **p}))
                for p in check.param_sets]
    real = all(v[0] for v in verdicts)
    always_failed = frozenset.intersection(*[v[1] for v in verdicts])
    choice = float(ctx.session.call(check.choice_function, expect_shape=(), timeout=ctx.left())) != 0.0
    reason = float(ctx.session.call(check.reason_function, expect_shape=(), timeout=ctx.left()))
    key = str(int(reason)) if reason == int(reason) else str(reason)
    claim = check.reasons.get(key)
    if claim is None:
        return _result(check, check.choice_share if choice == real else 0.0,
                       f"reason {reason:g} is not one of the numbered reasons ({', '.join(check.reasons)})")
    reason_ok = (claim == "yes") if real else (claim.startswith("no:") and claim[3:] in always_failed)
    share = (check.choice_share if choice == real else 0.0) + ((1 - check.choice_share) if reason_ok else 0.0)
    if choice != real:
        # the choice decides what the reason is for: a right reason for a wrong choice earns nothing
        share = 0.0
        # name the tests, not which of them fail: the reason is the student's to find
        tests = "symmetric and positive definite M, eq. 10.49, G = dP/dq, dissipative friction, passivity"
        msg = (f"you answer that these equations {'can' if choice else 'cannot'} describe a real mechanism, but "
               + ("they cannot: they fail a structural test that every system derived from a kinetic and a "
                  f"potential energy passes ({tests}); find which" if not real else
                  f"they pass every structural test of a rigid-body system ({tests})"))
        return _result(check, share, msg)
    if reason_ok:
        return _result(check, share, f"right: {'a real system' if real else 'not a real system'}, and reason "
                                     f"{key} is borne out by the plausibility checker.")
    if claim == "yes":
        why = "it is a reason for a real system, but you chose 'no'"
    elif claim[3:] in set().union(*[v[1] for v in verdicts]):
        why = (f"'{claim[3:]}' fails only for some parameter values, so it is not why these equations can never "
               "describe a mechanism")
    else:
        why = f"the plausibility checker finds '{claim[3:]}' holds for these equations"
    return _result(check, share, f"the choice is right, but reason {key} is not: {why}")


#: type -> implementation (merged into app.grading.checks.CHECK_TYPES)
DESIGN_CHECK_TYPES = {
    "cartesian_model": _run_cartesian_model,
    "cartesian_critically_damped": _run_cartesian_damped,
    "sensitivity": _run_sensitivity,
    "update_rate": _run_update_rate,
    "plausibility_answer": _run_plausibility_answer,
}
