"""What every check type shares: the spec base classes, a run case, the check's context, helpers.

Kept apart from :mod:`app.grading.checks` (the registry of check types) so that
the modules defining further check types (:mod:`app.grading.checks_design`,
:mod:`app.grading.checks_lyapunov`) can build on it without importing the registry.
"""

from __future__ import annotations

import re
import time
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.grading.expr import Term, evaluate
from app.grading.report import CheckResult
from app.grading.runner import STUDENT_ERROR_NAMES, Session, StudentCodeError
from app.sim.simulator import SimResult

if TYPE_CHECKING:
    from app.grading.exercise import Exercise

__all__ = ["Range", "TermSpec", "RunCase", "Context"]

Range = tuple[float, float]


class _Spec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class _Check(_Spec):
    name: str = Field(description="shown to the student")
    points: float = Field(gt=0, description="points for this check")
    visibility: Literal["visible", "hidden", "after_due_date"] = "visible"
    time_limit: float = Field(30.0, gt=0, le=600, description="wall-clock limit for this check [s]")
    call_timeout: float = Field(2.0, gt=0, le=60, description="wall-clock limit for one call of a student function [s]")
    seed: Optional[int] = Field(None, description="seed of the sampled states; default: derived from the name")

    def uses(self) -> list[str]:
        """The student functions this check calls."""
        raise NotImplementedError


class TermSpec(_Spec):
    name: str = Field(description="how feedback names the term, e.g. '3 thd^2'")
    expr: str = Field(description="the term as a formula of the state names and parameters")
    part: Literal["alpha", "beta", "value"] = "value"
    in_model: bool = Field(True, description="False for a plausible wrong term the model does not have")
    variant_of: Optional[str] = Field(None, description="for a wrong term: the model term it is a wrong form of "
                                                        "(costs that term's credit only)")

    @model_validator(mode="after")
    def _variant_is_wrong(self) -> "TermSpec":
        if self.variant_of is not None and self.in_model:
            raise ValueError(f"term {self.name!r}: variant_of is for wrong terms (in_model = false)")
        return self

    def term(self) -> Term:
        """The evaluator's :class:`~app.grading.expr.Term`."""
        return Term(self.name, self.expr, self.in_model, self.variant_of)


class RunCase(_Spec):
    """One simulated run: a trajectory, an initial state, optional disturbance and payload."""

    label: str = ""
    trajectory: dict[str, Any]
    q0: Optional[list[float]] = None
    qd0: Optional[list[float]] = None
    duration: float = Field(1.5, gt=0, le=20)
    disturbance: Optional[dict[str, Any]] = None
    params: dict[str, Any] = Field(default_factory=dict, description="plant parameters for this case only")
    configure: Optional[list[float]] = Field(None, description="arguments of the student's configure() before the run")
    max_error: Optional[float] = None
    rms_error: Optional[float] = None
    final_error: Optional[float] = None
    no_overshoot: bool = False


@dataclass
class Context:
    """What a check may use: the exercise, the student's session, its deadline and a seeded generator."""

    exercise: "Exercise"
    session: Session
    deadline: float
    rng: np.random.Generator
    call_timeout: float = 2.0

    def left(self) -> float:
        """Time allowed for the next student call: the per-call limit or what is left of the check."""
        return max(1e-3, min(self.call_timeout, self.deadline - time.monotonic()))


def _seed(exercise_id: str, check: _Check) -> int:
    return check.seed if check.seed is not None else zlib.crc32(f"{exercise_id}/{check.name}".encode())


def _fmt(x: Any) -> str:
    a = np.asarray(x, dtype=float)
    if a.size == 1:
        return f"{float(a.reshape(-1)[0]):.6g}"
    return "[" + ", ".join(f"{v:.4g}" for v in a.reshape(-1)) + "]"


def _at(names: list[str], values: dict[str, Any], i: int) -> str:
    return ", ".join(f"{k} = {float(np.atleast_1d(values[k])[i]):.4g}" for k in names)


def _sample(ranges: dict[str, Range], where: list[str], n: int, rng: np.random.Generator,
            fixed: dict[str, float]) -> dict[str, np.ndarray]:
    """n states drawn uniformly in the ranges, kept where every ``where`` formula is > 0."""
    keep: dict[str, list[float]] = {k: [] for k in ranges}
    for _ in range(200):
        draw = {k: rng.uniform(lo, hi, size=4 * n) for k, (lo, hi) in ranges.items()}
        ok = np.ones(4 * n, dtype=bool)
        for w in where:
            ok &= evaluate(w, {**fixed, **draw}) > 0
        for k in ranges:
            keep[k].extend(draw[k][ok].tolist())
        if len(next(iter(keep.values()))) >= n:
            break
    else:
        raise ValueError("the sampling ranges and 'where' conditions leave no states to test")
    return {k: np.array(v[:n]) for k, v in keep.items()}


def _fail(check: _Check, message: str, **details: Any) -> CheckResult:
    return CheckResult(check.name, check.type, 0.0, check.points, False, message, check.visibility,
                       details=details)


def _decimate(n: int, points: int = 200) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(points, n)).round().astype(int))


def _run_failed(res: SimResult) -> str | None:
    if res.ok:
        return None
    # The simulator prefixes the exception's class name; the student needs only our message.
    return "the simulation stopped: " + re.sub(rf"\b({STUDENT_ERROR_NAMES}): ", "", res.message)


def _plot(title: str, t: np.ndarray, series: dict[str, np.ndarray]) -> dict[str, Any]:
    idx = _decimate(len(t))
    out: dict[str, list[float]] = {}
    for label, arr in series.items():
        arr = np.asarray(arr)
        if arr.ndim == 1:
            out[label] = arr[idx].tolist()
        else:
            for j in range(arr.shape[1]):
                out[f"{label} (joint {j + 1})" if arr.shape[1] > 1 else label] = arr[idx, j].tolist()
    return {"title": title, "x_label": "t [s]", "y_label": "error E = q_d - q", "t": t[idx].tolist(),
            "series": out}


def _student_gains(ctx: Context, args: list[float], n: int) -> tuple[np.ndarray, np.ndarray]:
    g = ctx.session.call("gains", *args, timeout=ctx.left())
    if g.size == 2 * n:
        g = g.reshape(2, n)
    elif g.size == 2:  # one scalar pair for every joint
        g = np.repeat(g.reshape(2, 1), n, axis=1)
    else:
        raise StudentCodeError(f"gains() must return (kp, kv): two numbers, or two arrays of {n}; "
                               f"got an array of shape {g.shape}")
    return g[0], g[1]


def expected_critically_damped(t: np.ndarray, e0: np.ndarray, ed0: np.ndarray, w: float) -> np.ndarray:
    """Solution of edd + 2 w ed + w^2 e = 0 (eq. 10.18 with kp = w^2, kv = 2 w): (e0 + (ed0 + w e0) t) e^(-w t)."""
    t = t[:, None]
    return (e0 + (ed0 + w * e0) * t) * np.exp(-w * t)


def _overshoot(e: np.ndarray, e0: np.ndarray) -> np.ndarray:
    """Largest excursion past zero, as a fraction of |e0|, per joint (0 where e0 = 0)."""
    out = np.zeros(e.shape[1])
    for j in range(e.shape[1]):
        if abs(e0[j]) > 1e-12:
            out[j] = max(0.0, float(np.max(-np.sign(e0[j]) * e[:, j]))) / abs(e0[j])
    return out


def _case_label(case: RunCase, k: int) -> str:
    return case.label or f"run {k + 1}"
