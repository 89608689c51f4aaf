"""The check types: declarative specs (from checks.toml) and their trusted implementations.

Each check type is a pydantic model (validated when the exercise is loaded)
and a function ``run(spec, ctx) -> CheckResult``. The student's code is only
ever reached through ``ctx.session`` (a separate process); everything that
decides the score -- the true plant, the simulation, the reference values,
the tolerances -- is computed here.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Annotated, Any, Callable, Literal, Optional, Union

import numpy as np
from pydantic import Field, model_validator

from app.dynamics import get_model
from app.grading.check_base import (Context, Range, RunCase, TermSpec, _at, _Check, _fail, _fmt, _plot,
                                    _case_label, _overshoot, _run_failed, _sample, _seed, _student_gains,
                                    expected_critically_damped)
from app.grading.checks_design import (CartesianDampedCheck, CartesianModelCheck, DESIGN_CHECK_TYPES,
                                       PlausibilityAnswerCheck, SensitivityCheck, UpdateRateCheck)
from app.grading.checks_lyapunov import (LYAPUNOV_CHECK_TYPES, LyapunovControlLawCheck,
                                         LyapunovConvergesCheck, LyapunovDecreaseCheck, LyapunovPositiveCheck,
                                         LyapunovRateCheck, LyapunovRunsCheck)
from app.grading.controllers import StudentControlLaw, StudentPartitioned
from app.grading.expr import diagnose_terms, evaluate, fit_factors, fit_terms
from app.grading.references import REFERENCES, simulate_trusted
from app.grading.report import CheckResult
from app.grading.runner import Session, StudentCodeError
from app.sim.simulator import SimResult

if TYPE_CHECKING:
    from app.grading.exercise import Exercise

__all__ = ["CheckSpec", "Context", "CHECK_TYPES", "run_check", "expected_critically_damped", "cartesian_line"]


# -- specs ----------------------------------------------------------------------------------
class AlphaBetaModelCheck(_Check):
    """alpha(state) = M and beta(state) = V + G + F of the true model at sampled states (eq. 10.14)."""

    type: Literal["alpha_beta_model"]
    params: dict[str, float] = Field(default_factory=dict, description="plant parameters over the exercise's")
    ranges: dict[str, Range] = Field(description="sampling interval of each state name")
    where: list[str] = Field(default_factory=list, description="formulas that must be > 0 at a sample")
    samples: int = Field(12, ge=1, le=200)
    rtol: float = 1e-6
    atol: float = 1e-9
    terms: list[TermSpec] = Field(default_factory=list)

    def uses(self) -> list[str]:
        return ["alpha", "beta"]


class GainsCriticalCheck(_Check):
    """gains(*args) = (kp, kv) with kp = k_CL and kv = 2 sqrt(k_CL) (eq. 10.18)."""

    type: Literal["gains_critical"]
    k_cl: float = Field(gt=0)
    args: list[float] = Field(default_factory=list, description="arguments passed to gains()")
    rtol: float = Field(1e-3, description="relative tolerance (lets 6.325 stand for 2 sqrt(10))")

    def uses(self) -> list[str]:
        return ["gains"]


class CriticallyDampedCheck(_Check):
    """Simulate the true plant under the student's law; compare E(t) with (e0 + (ed0 + w e0) t) exp(-w t)."""

    type: Literal["critically_damped_response"]
    mode: Literal["partitioned", "control"] = "partitioned"
    k_cl: float = Field(gt=0)
    gains_args: list[float] = Field(default_factory=list)
    params: dict[str, Any] = Field(default_factory=dict)
    cases: list[RunCase] = Field(min_length=1)
    tol_abs: float = Field(gt=0, description="allowed |E - E_expected| on top of tol_rel * max|E_expected| [rad or m]")
    tol_rel: float = Field(0.0, ge=0)

    def uses(self) -> list[str]:
        return ["alpha", "beta", "gains"] if self.mode == "partitioned" else ["control"]


class TrackingCheck(_Check):
    """Error bounds along trajectories, optionally against a trusted reference controller."""

    type: Literal["tracking"]
    mode: Literal["partitioned", "control"] = "control"
    gains_args: list[float] = Field(default_factory=list)
    params: dict[str, Any] = Field(default_factory=dict)
    cases: list[RunCase] = Field(min_length=1)
    reference_controller: Optional[dict[str, Any]] = Field(
        None, description="a registered controller run on the same case; the student's error must stay within "
                          "max_deviation of its error")
    reference_estimate: dict[str, Any] = Field(default_factory=dict,
                                               description="parameters of the reference controller's estimate")
    max_deviation: Optional[float] = None
    compare_controller: Optional[dict[str, Any]] = Field(
        None, description="a controller shown for comparison only (e.g. the independent-joint PD)")
    compare_label: str = "comparison controller"

    def uses(self) -> list[str]:
        return ["alpha", "beta", "gains"] if self.mode == "partitioned" else ["control"]


class ExpressionCheck(_Check):
    """A student's formula against a trusted reference (measured by simulation where possible)."""

    type: Literal["expression"]
    function: str
    args: list[str] = Field(description="argument names, in the student's order")
    reference: str = Field(description="key of app.grading.references.REFERENCES")
    cases: list[dict[str, float]] = Field(min_length=1)
    rtol: float = 1e-3
    atol: float = 1e-9
    factors: list[TermSpec] = Field(
        default_factory=list, description="the closed form as a product of factors (wrong forms with in_model = "
                                          "false); with them a wrong answer earns a share per right factor")
    probe_ranges: dict[str, Range] = Field(default_factory=dict,
                                           description="where the factors are probed: a range for every argument")
    probes: int = Field(16, ge=4, le=200)
    constant_hint: str = Field("", description="added to the feedback when the answer is the right one times a "
                                               "constant (e.g. the coefficients to check, with their numbers)")

    @model_validator(mode="after")
    def _probes_cover_args(self) -> "ExpressionCheck":
        missing = [a for a in self.args if self.factors and a not in self.probe_ranges]
        if missing:
            raise ValueError(f"factors need probe_ranges for every argument; missing {', '.join(missing)}")
        return self

    def uses(self) -> list[str]:
        return [self.function]


class ArgmaxCheck(_Check):
    """Where a trusted magnitude is largest: the student's answer must reach (1 - rtol) of the maximum."""

    type: Literal["argmax"]
    function: str
    variable: str = "theta"
    reference: str
    case: dict[str, float]
    domain: Range
    grid: int = Field(2001, ge=11, le=200_001)
    rtol: float = 1e-3

    def uses(self) -> list[str]:
        return [self.function]


class ClosedLoopOdeCheck(_Check):
    """The student's closed-loop acceleration f(state, desired, params) against the true closed loop."""

    type: Literal["closed_loop_ode"]
    function: str
    args: list[str]
    reference: str
    ranges: dict[str, Range]
    samples: int = Field(12, ge=1, le=200)
    rtol: float = 1e-6
    atol: float = 1e-9
    terms: list[TermSpec] = Field(default_factory=list)

    def uses(self) -> list[str]:
        return [self.function]


class PredicateCheck(_Check):
    """A yes/no function of the state (e.g. where a design is valid) against a trusted formula > 0.

    The student returns a number: non-zero means yes (the sandbox passes floats only).
    """

    type: Literal["predicate"]
    function: str
    args: list[str]
    truth: str = Field("", description="formula; the right answer is True where it is > 0 (or give conditions)")
    conditions: list[TermSpec] = Field(
        default_factory=list, description="the design is valid where every condition's formula is > 0; each "
                                          "condition the student gets right earns its share of the points")
    params: dict[str, float] = Field(default_factory=dict)
    points_at: list[dict[str, float]] = Field(default_factory=list, description="states always asked about")
    ranges: dict[str, Range] = Field(default_factory=dict)
    samples: int = Field(20, ge=0, le=500)

    @model_validator(mode="after")
    def _truth_or_conditions(self) -> "PredicateCheck":
        if not self.truth and not self.conditions:
            raise ValueError("a predicate check needs truth or conditions")
        return self

    def uses(self) -> list[str]:
        return [self.function]


CheckSpec = Annotated[Union[AlphaBetaModelCheck, GainsCriticalCheck, CriticallyDampedCheck, TrackingCheck,
                            ExpressionCheck, ArgmaxCheck, ClosedLoopOdeCheck, PredicateCheck,
                            CartesianModelCheck, CartesianDampedCheck, SensitivityCheck, UpdateRateCheck,
                            PlausibilityAnswerCheck,
                            LyapunovControlLawCheck, LyapunovPositiveCheck, LyapunovDecreaseCheck, LyapunovRunsCheck,
                            LyapunovRateCheck, LyapunovConvergesCheck],
                      Field(discriminator="type")]


# -- alpha_beta_model ----------------------------------------------------------------------
def _run_alpha_beta(check: AlphaBetaModelCheck, ctx: Context) -> CheckResult:
    ex = ctx.exercise
    params = {**ex.meta.params, **check.params}
    model = get_model(ex.meta.model, params)
    n = model.n
    names = ex.meta.state_names
    samples = _sample(check.ranges, check.where, check.samples, ctx.rng, params)
    extra = [float(params[p]) for p in ex.meta.param_args]
    got = {"alpha": [], "beta": []}
    need = {"alpha": [], "beta": []}
    for i in range(check.samples):
        q = np.array([samples[k][i] for k in names[:n]])
        qd = np.array([samples[k][i] for k in names[n:]])
        state = (q[0], qd[0]) if n == 1 else (q, qd)
        a, b = ctx.session.call_many(["alpha", "beta"], *state, *extra, expect_shapes=[(n, n), (n,)],
                                     timeout=ctx.left())
        got["alpha"].append(a)
        got["beta"].append(b)
        need["alpha"].append(model.mass_matrix(q, qd))
        need["beta"].append(model.bias(q, qd))
    variables = {**params, **samples}
    notes, share = [], 0.0
    for part, model_name in (("alpha", "M"), ("beta", "V + G + F")):
        g, t = np.array(got[part]), np.array(need[part])
        err = np.abs(g - t).reshape(check.samples, -1).max(axis=1)
        bound = (check.atol + check.rtol * np.abs(t)).reshape(check.samples, -1).max(axis=1)
        bad = err > bound
        if not np.any(bad):
            share += 0.5
            continue
        i = int(np.argmax(err / np.maximum(bound, 1e-300)))
        where = _at(names, samples, i)
        explained = None
        if n == 1:
            terms = [tt.term() for tt in check.terms if tt.part == part]
            if terms:
                basis = np.column_stack([np.broadcast_to(evaluate(tt.expr, variables), (check.samples,))
                                         for tt in terms])
                explained = diagnose_terms((g - t).reshape(-1), basis, terms, part,
                                           float(np.max(np.abs(t))) + 1.0)
        head = "; ".join(explained) if explained else f"{part} does not match the model's {model_name}"
        notes.append(f"{head}: at {where} you give {part} = {_fmt(g[i])}, the model needs {_fmt(t[i])} "
                     f"({int(bad.sum())} of {check.samples} sampled states differ)")
    domain = ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in check.ranges.items())
    if check.where:
        domain += " where " + " and ".join(f"{w} > 0" for w in check.where)
    if not notes:
        msg = f"alpha and beta match M and V + G + F of the model at {check.samples} states ({domain})."
    else:
        msg = "\n".join(notes)
    return CheckResult(check.name, check.type, round(share * check.points, 6), check.points, share == 1.0, msg,
                       check.visibility, details={"domain": domain, "samples": check.samples})


# -- gains_critical ----------------------------------------------------------------------------
def _run_gains(check: GainsCriticalCheck, ctx: Context) -> CheckResult:
    n = ctx.exercise.n
    kp, kv = _student_gains(ctx, check.args, n)
    kp_need, kv_need = check.k_cl, 2.0 * math.sqrt(check.k_cl)
    notes = []
    if not np.allclose(kp, kp_need, rtol=check.rtol, atol=0):
        notes.append(f"kp = {_fmt(kp)}, but the closed-loop stiffness k_CL = {check.k_cl:g} needs kp = {kp_need:g}")
    if not np.allclose(kv, kv_need, rtol=check.rtol, atol=0):
        zeta = kv / (2.0 * np.sqrt(np.abs(kp))) if np.all(kp > 0) else np.full(n, np.nan)
        if np.allclose(zeta, 1.0, rtol=check.rtol, atol=0):
            why = "your pair is critically damped, but for the stiffness kp you chose"
        else:
            why = f"your damping ratio kv / (2 sqrt(kp)) is {_fmt(zeta)}, it must be 1"
        notes.append(f"kv = {_fmt(kv)}: critical damping with kp = k_CL needs kv = 2 sqrt(k_CL) = {kv_need:.6g}"
                     f" ({why})")
    ok = not notes
    msg = (f"kp = {_fmt(kp)}, kv = {_fmt(kv)}: critically damped with k_CL = {check.k_cl:g}." if ok
           else "\n".join(notes))
    return CheckResult(check.name, check.type, check.points if ok else 0.0, check.points, ok, msg,
                       check.visibility, details={"kp": kp.tolist(), "kv": kv.tolist()})


# -- simulated runs ------------------------------------------------------------------------------


def cartesian_line(arm_params: dict[str, Any], start: list[float], end: list[float], duration: float,
                   samples: int = 81, elbow: str = "up") -> dict[str, Any]:
    """A straight tool line (x, y, phi) with quintic timing, sampled through inverse kinematics.

    The project has no Cartesian trajectory type yet, so the line is turned
    into a ``"sampled"`` joint trajectory (C2 spline through the IK
    solutions); with 81 samples over a 2 s move the spline follows the IK
    path to better than 1e-5 rad.
    """
    arm = get_model("three_link_arm", arm_params)
    t = np.linspace(0.0, duration, samples)
    s = t / duration
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5  # quintic: zero velocity and acceleration at both ends
    a, b = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    q = [arm.inverse_kinematics(a + (b - a) * u, elbow=elbow) for u in blend]
    return {"type": "sampled", "t": t.tolist(), "q": np.array(q).tolist(), "bc_type": "clamped"}


def _trajectory(spec: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    if spec.get("type") == "cartesian_line":
        extra = {k: v for k, v in spec.items() if k not in ("type", "start", "end", "duration")}
        return cartesian_line(params, spec["start"], spec["end"], spec["duration"], **extra)
    return dict(spec)


def _simulate_case(check: CriticallyDampedCheck | TrackingCheck, case: RunCase, ctx: Context,
                   gains: tuple[np.ndarray, np.ndarray] | None) -> tuple[SimResult, dict[str, Any], dict[str, Any]]:
    ex = ctx.exercise
    params = {**ex.meta.params, **check.params, **case.params}
    plant = get_model(ex.meta.model, params)
    traj = _trajectory(case.trajectory, params)
    if case.configure is not None:
        # configure() returns what it stored, so that a "return nothing" slip is visible.
        got = ctx.session.call("configure", *case.configure, timeout=ctx.left())
        if got.size != 1 or not np.isclose(float(got.reshape(-1)[0]), case.configure[0], rtol=1e-12):
            raise StudentCodeError(f"configure({case.configure[0]:g}) must return the payload mass it stored, "
                                   f"got {_fmt(got)}")
    deadline = ctx.deadline
    if check.mode == "partitioned":
        extra = [float(params[p]) for p in ex.meta.param_args]
        ctrl = StudentPartitioned(plant, ctx.session, deadline, gains[0], gains[1], extra,
                                  call_timeout=ctx.call_timeout)
    else:
        ctrl = StudentControlLaw(plant, ctx.session, deadline, call_timeout=ctx.call_timeout)
    res = simulate_trusted(ex.meta.model, params, {"name": "partitioned"}, traj, q0=case.q0, qd0=case.qd0,
                           duration=case.duration, disturbance=case.disturbance, controller_obj=ctrl)
    return res, params, traj


def _percent(fraction: float) -> str:
    """0.0312 -> '3.1 %', 3.1 -> '310 %' (no exponent notation in feedback)."""
    p = 100.0 * fraction
    return f"{p:.2g} %" if p < 100 else f"{p:.0f} %"


def _run_critically_damped(check: CriticallyDampedCheck, ctx: Context) -> CheckResult:
    n = ctx.exercise.n
    gains = _student_gains(ctx, check.gains_args, n) if check.mode == "partitioned" else None
    w = math.sqrt(check.k_cl)
    passed, notes, plot, dev_all, first = 0, [], None, [], None
    for k, case in enumerate(check.cases):
        res, params, _ = _simulate_case(check, case, ctx, gains)
        label = _case_label(case, k)
        stop = _run_failed(res)
        if stop:
            notes.append(f"{label}: {stop}")
            continue
        e, ed = res.error, res.error_dot
        expect = expected_critically_damped(res.t, e[0], ed[0], w)
        if first is None:
            first = (label, res.t, e, expect)
        dev = np.abs(e - expect)
        tol = check.tol_abs + check.tol_rel * float(np.max(np.abs(expect)))
        worst = float(dev.max())
        dev_all.append(worst)
        over = _overshoot(e, e[0])
        k_t, j = np.unravel_index(int(np.argmax(dev)), dev.shape)
        if worst <= tol:
            passed += 1
            # from a start with an error rate, the critically damped response itself may cross zero once:
            # then the overshoot is said next to the ideal one's, or "310 %" on a passing run reads as a fault
            ideal = float(_overshoot(expect, e[0]).max())
            shown = (f"overshoot {_percent(over.max())} of the initial error, as the critically damped response "
                     f"from this start ({_percent(ideal)})" if ideal > 0.01
                     else f"overshoot {_percent(over.max())} of the initial error")
            notes.append(f"{label}: E(t) follows the critically damped response within {worst:.2g} "
                         f"(tolerance {tol:.2g}); {shown}")
        else:
            jn = f" of joint {j + 1}" if n > 1 else ""
            notes.append(f"{label}: the error{jn} leaves the critically damped response (w = sqrt(k_CL) = {w:.4g} "
                         f"1/s): at t = {res.t[k_t]:.3f} s E = {e[k_t, j]:.4g}, expected {expect[k_t, j]:.4g} "
                         f"(deviation {worst:.3g} > tolerance {tol:.2g})"
                         + (f"; it overshoots by {100 * over.max():.3g} % of the initial error" if over.max() > 0.01
                            else ""))
            if plot is None:
                plot = _plot(f"{check.name}: {label}", res.t, {"your error": e, "critically damped": expect})
    if plot is None and first is not None:
        plot = _plot(f"{check.name}: {first[0]}", first[1], {"your error": first[2], "critically damped": first[3]})
    ok = passed == len(check.cases)
    pts = round(check.points * passed / len(check.cases), 6)
    return CheckResult(check.name, check.type, pts, check.points, ok, "\n".join(notes), check.visibility, plot,
                       details={"max_deviation": dev_all, "tol_abs": check.tol_abs, "tol_rel": check.tol_rel})


def _how_far_off(value: float, expected: float) -> str:
    """Direction and size of a wrong number, without giving the right one."""
    if abs(expected) < 1e-12:
        return "it should be zero here"
    if value == 0.0:
        return "it should not be zero here"
    if (value > 0) != (expected > 0):
        return "it has the wrong sign"
    rel = abs(value - expected) / abs(expected)
    return f"about {rel:.0%} too {'large' if abs(value) > abs(expected) else 'small'} in size"


def _run_tracking(check: TrackingCheck, ctx: Context) -> CheckResult:
    n = ctx.exercise.n
    gains = _student_gains(ctx, check.gains_args, n) if check.mode == "partitioned" else None
    passed, notes, plot, details = 0, [], None, []
    for k, case in enumerate(check.cases):
        res, params, traj = _simulate_case(check, case, ctx, gains)
        label = _case_label(case, k)
        stop = _run_failed(res)
        if stop:
            notes.append(f"{label}: {stop}")
            continue
        e = res.error
        problems: list[str] = []
        max_e = float(np.max(np.abs(e)))
        rms = float(np.sqrt(np.mean(np.sum(e**2, axis=1))))
        final = float(np.max(np.abs(e[-1])))
        if case.max_error is not None and max_e > case.max_error:
            kt, j = np.unravel_index(int(np.argmax(np.abs(e))), e.shape)
            problems.append(f"max |E| = {max_e:.3g} > {case.max_error:.3g} (joint {j + 1} at t = {res.t[kt]:.3f} s)")
        if case.rms_error is not None and rms > case.rms_error:
            problems.append(f"rms error {rms:.3g} > {case.rms_error:.3g}")
        if case.final_error is not None and final > case.final_error:
            problems.append(f"error at the end {final:.3g} > {case.final_error:.3g}")
        if case.no_overshoot:
            over = _overshoot(e, e[0])
            if over.max() > 0.02:
                problems.append(f"overshoot {100 * over.max():.3g} % (joint {int(np.argmax(over)) + 1}); a "
                                "critically damped loop has none")
        series: dict[str, np.ndarray] = {"your error": e}
        ref_dev = None
        if check.reference_controller is not None:
            ref = simulate_trusted(ctx.exercise.meta.model, params, dict(check.reference_controller), traj,
                                   estimate=check.reference_estimate or None, q0=case.q0, qd0=case.qd0,
                                   duration=case.duration, disturbance=case.disturbance)
            if check.max_deviation is not None and not (ref.ok and len(ref.t) == len(res.t)):
                # Fail closed: a deviation that cannot be measured is a grader fault (run_check turns it
                # into a failed check, reason "grader_error"), never a free pass for the student.
                why = ref.message if not ref.ok else f"{len(ref.t)} ticks instead of {len(res.t)}"
                raise RuntimeError(f"{label}: the trusted reference run failed ({why}), so max_deviation "
                                   "could not be evaluated")
            if ref.ok and len(ref.t) == len(res.t):
                ref_dev = float(np.max(np.abs(e - ref.error)))
                series["reference law"] = ref.error
                if check.max_deviation is not None and ref_dev > check.max_deviation:
                    problems.append(f"your error differs from that of the complete-model decoupling law by up to "
                                    f"{ref_dev:.3g} (allowed {check.max_deviation:.2g})")
        cmp_text = ""
        if check.compare_controller is not None:
            cmp = simulate_trusted(ctx.exercise.meta.model, params, dict(check.compare_controller), traj,
                                   q0=case.q0, qd0=case.qd0, duration=case.duration, disturbance=case.disturbance)
            if cmp.ok:
                series[check.compare_label] = cmp.error
                cmp_text = (f"; the {check.compare_label} reaches max |E| = {float(np.max(np.abs(cmp.error))):.3g}, "
                            f"rms {float(np.sqrt(np.mean(np.sum(cmp.error**2, axis=1)))):.3g}")
        details.append({"label": label, "max_error": max_e, "rms_error": rms, "final_error": final,
                        "reference_deviation": ref_dev})
        if problems:
            notes.append(f"{label}: " + "; ".join(problems) + cmp_text)
        else:
            passed += 1
            notes.append(f"{label}: max |E| = {max_e:.3g}, rms {rms:.3g}, final {final:.3g}{cmp_text}")
        if plot is None and (problems or k == len(check.cases) - 1):
            plot = _plot(f"{check.name}: {label}", res.t, series)
    ok = passed == len(check.cases)
    pts = round(check.points * passed / len(check.cases), 6)
    return CheckResult(check.name, check.type, pts, check.points, ok, "\n".join(notes), check.visibility, plot,
                       details={"cases": details})


# -- expression, argmax, closed-loop ODE, predicate -------------------------------------------------
def _reference(key: str) -> Callable[..., Any]:
    try:
        return REFERENCES[key]
    except KeyError:
        raise ValueError(f"unknown reference {key!r}; known: {', '.join(sorted(REFERENCES))}") from None


def _run_expression(check: ExpressionCheck, ctx: Context) -> CheckResult:
    ref = _reference(check.reference)
    rows, notes, ratios = [], [], []
    for case in check.cases:
        args, expected, note = ref(case)
        value = float(ctx.session.call(check.function, *[args[a] for a in check.args], expect_shape=(),
                                       timeout=ctx.left()))
        good = abs(value - expected) <= check.atol + check.rtol * abs(expected)
        rows.append(good)
        if abs(expected) > 1e-12:
            ratios.append(value / expected)
        if not good:
            shown = ", ".join(f"{a} = {args[a]:.6g}" for a in check.args)
            # how far off and in which direction, not the number itself (that would be an answer key)
            notes.append(f"{check.function}({shown}) = {value:.6g}: {_how_far_off(value, expected)}")
    passed = sum(rows)
    share = passed / len(rows)
    fit = _expression_factors(check, ctx) if passed < len(rows) and check.factors else None
    if check.factors and passed < len(rows):
        # Partial credit per factor of the closed form; an answer the factors cannot explain earns
        # nothing (credit per case would pay for numbers fitted to the cases shown).
        share = fit.share if fit is not None else 0.0
        if fit is not None:
            n_model = sum(1 for f in check.factors if f.in_model)
            notes.insert(0, "; ".join(fit.notes) + f" ({max(0, n_model - len(fit.wrong))} of {n_model} factors right)")
    elif passed < len(rows) and len(ratios) == len(rows) and np.ptp(ratios) < 1e-3 * max(1.0, abs(ratios[0])):
        r = ratios[0]
        if abs(r) < 1e-3:
            hint = "your answer is zero everywhere, but the simulated arm does rest with an error"
        elif abs(r + 1) < 1e-3:
            hint = "the sign is wrong"
        else:
            hint = f"your answer is {r:.3g} times the true error everywhere"
        notes.insert(0, f"{hint} (E = q_d - q: a positive E means the arm rests at a smaller angle than the goal)"
                        + (f"; {check.constant_hint}" if check.constant_hint else ""))
    ok = passed == len(rows)
    msg = (f"matches the simulated steady-state error in all {len(rows)} cases (rtol {check.rtol:g})." if ok
           else "\n".join(notes))
    return CheckResult(check.name, check.type, round(check.points * share, 6), check.points, ok, msg,
                       check.visibility, details={"cases": len(rows), "wrong_factors": fit.wrong if fit else None})


def _expression_factors(check: ExpressionCheck, ctx: Context) -> Any:
    """The student's formula at probe states, explained factor by factor (:func:`fit_factors`)."""
    probe = _sample(check.probe_ranges, [], check.probes, ctx.rng, {})
    got = np.array([float(ctx.session.call(check.function, *[probe[a][i] for a in check.args], expect_shape=(),
                                           timeout=ctx.left())) for i in range(check.probes)])
    values = [evaluate(f.expr, probe) for f in check.factors]
    truth = np.prod([np.broadcast_to(v, (check.probes,)) for f, v in zip(check.factors, values) if f.in_model],
                    axis=0)
    return fit_factors(got, truth, [f.term() for f in check.factors], values, "your answer")


def _run_argmax(check: ArgmaxCheck, ctx: Context) -> CheckResult:
    f = _reference(check.reference)
    x = float(ctx.session.call(check.function, expect_shape=(), timeout=ctx.left()))
    grid = np.linspace(check.domain[0], check.domain[1], check.grid)
    vals = f(grid, check.case)
    best = float(np.max(vals))
    at = float(f(np.array([x]), check.case)[0])
    ok = at >= (1.0 - check.rtol) * best
    v = check.variable
    msg = (f"{v} = {x:.6g} is where the magnitude is largest ({at:.4g})." if ok else
           f"at {v} = {x:.6g} the magnitude is {at:.4g}, but it reaches {best:.4g} at {v} = "
           f"{grid[int(np.argmax(vals))]:.4g}")
    return CheckResult(check.name, check.type, check.points if ok else 0.0, check.points, ok, msg, check.visibility)


def _run_closed_loop(check: ClosedLoopOdeCheck, ctx: Context) -> CheckResult:
    ref = _reference(check.reference)
    samples = _sample(check.ranges, [], check.samples, ctx.rng, {})
    truth = np.asarray(ref(samples), dtype=float)
    got = np.array([float(ctx.session.call(check.function, *[samples[a][i] for a in check.args], expect_shape=(),
                                           timeout=ctx.left())) for i in range(check.samples)])
    err = np.abs(got - truth)
    bad = err > check.atol + check.rtol * np.abs(truth)
    if not np.any(bad):
        return CheckResult(check.name, check.type, check.points, check.points, True,
                           f"matches the closed-loop dynamics at {check.samples} sampled states.", check.visibility)
    terms = [t.term() for t in check.terms]
    fit = None
    if terms:
        basis = np.column_stack([np.broadcast_to(evaluate(t.expr, samples), (check.samples,)) for t in terms])
        fit = fit_terms(got - truth, basis, terms, "your thdd", float(np.max(np.abs(truth))) + 1.0)
    i = int(np.argmax(err))
    # Partial credit per term, as a teacher marks a derivation: each right term of the closed loop
    # earns its share; a difference no combination of the listed terms explains earns nothing.
    share = fit.share if fit is not None else 0.0
    head = "; ".join(fit.notes) if fit is not None else "your closed-loop acceleration does not match"
    if fit is not None:
        n_model = sum(1 for t in terms if t.in_model)
        head += f" ({max(0, n_model - len(fit.wrong))} of {n_model} terms right)"
    msg = (f"{head}: at {_at(check.args, samples, i)} you give {got[i]:.6g}, {_how_far_off(got[i], truth[i])} "
           f"({int(bad.sum())} of {check.samples} states differ)")
    return CheckResult(check.name, check.type, round(share * check.points, 6), check.points, False, msg,
                       check.visibility, details={"wrong_terms": fit.wrong if fit is not None else None})


def _run_predicate(check: PredicateCheck, ctx: Context) -> CheckResult:
    pts = {k: [p[k] for p in check.points_at] for k in check.args}
    if check.samples and check.ranges:
        drawn = _sample(check.ranges, [], check.samples, ctx.rng, {})
        for k in check.args:
            pts[k] = list(pts[k]) + drawn[k].tolist()
    values = {k: np.array(v, dtype=float) for k, v in pts.items()}
    variables = {**check.params, **values}
    n_states = len(values[check.args[0]])
    held = np.array([np.broadcast_to(evaluate(c.expr, variables) > 0, (n_states,)) for c in check.conditions])
    truth = (held.all(axis=0) if check.conditions
             else np.broadcast_to(evaluate(check.truth, variables) > 0, (n_states,)))
    answers = np.array([float(ctx.session.call(check.function, *[values[a][i] for a in check.args],
                                               expect_shape=(), timeout=ctx.left())) != 0.0
                        for i in range(n_states)])
    wrong = np.flatnonzero(answers != truth)
    if wrong.size == 0:
        return CheckResult(check.name, check.type, check.points, check.points, True,
                           f"right at all {n_states} states asked about.", check.visibility)
    i = int(wrong[0])
    msg = (f"at {_at(check.args, values, i)} you answer {'valid' if answers[i] else 'not valid'}, but the design is "
           f"{'valid' if truth[i] else 'not valid'} there ({wrong.size} of {n_states} answers wrong)")
    share, missed = 0.0, []
    if check.conditions:
        # A condition is judged where every other condition holds, so that there the right answer is the
        # condition itself; right there everywhere, it earns its share (partial credit per term).
        for k, cond in enumerate(check.conditions):
            probe = np.delete(held, k, axis=0).all(axis=0)
            if np.any(answers[probe] != truth[probe]):
                missed.append(cond.name)
        n = len(check.conditions)
        share = (n - len(missed)) / n
        if not missed:
            share = (n - 1) / n  # every condition right where it is alone, wrong where several fail at once
        right = [c.name for c in check.conditions if c.name not in missed]
        msg += ("; your answer misses the condition " + " and ".join(missed) if missed else "")
        msg += ("; right about " + " and ".join(right) if right else "")
    return CheckResult(check.name, check.type, round(share * check.points, 6), check.points, False, msg,
                       check.visibility, details={"missed_conditions": missed})


#: type -> implementation
CHECK_TYPES: dict[str, Callable[[Any, Context], CheckResult]] = {
    "alpha_beta_model": _run_alpha_beta,
    "gains_critical": _run_gains,
    "critically_damped_response": _run_critically_damped,
    "tracking": _run_tracking,
    "expression": _run_expression,
    "argmax": _run_argmax,
    "closed_loop_ode": _run_closed_loop,
    "predicate": _run_predicate,
    **DESIGN_CHECK_TYPES,
    **LYAPUNOV_CHECK_TYPES,
}


def run_check(check: Any, exercise: "Exercise", session: Session, time_limit: float) -> CheckResult:
    """Run one check; a failure of the student's code becomes a failed check, never an exception."""
    start = time.monotonic()
    ctx = Context(exercise, session, start + min(time_limit, check.time_limit),
                  np.random.default_rng(_seed(exercise.meta.id, check)), check.call_timeout)
    try:
        result = CHECK_TYPES[check.type](check, ctx)
    except StudentCodeError as exc:
        result = _fail(check, str(exc), reason=exc.kind)
    except Exception as exc:  # noqa: BLE001 - a grader fault must not sink the other checks
        result = _fail(check, "the grader could not run this check (not your fault; please tell the instructor)",
                       reason="grader_error", error=f"{type(exc).__name__}: {exc}")
    from dataclasses import replace
    return replace(result, elapsed=round(time.monotonic() - start, 3))
