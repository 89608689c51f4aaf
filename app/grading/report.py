"""The grading report: per-check results and the student's view of them."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal, Mapping

__all__ = ["Visibility", "CheckResult", "Report"]

Visibility = Literal["visible", "hidden", "after_due_date"]


@dataclass(frozen=True)
class CheckResult:
    """The outcome of one check.

    ``points`` may be partial (checks made of several cases give a share
    per passed case); ``passed`` is True only when every case passed.
    ``plot`` is JSON-ready plot data (``{"t": [...], "series": {label: [...]}}``, or a state plane
    ``{"kind": "plane", "x", "y", "z", "rising", ...}`` of the Lyapunov checks) or ``None``; ``details`` holds numbers for instructors (tolerances,
    measured deviations, parameters), never shown for hidden checks.
    """

    name: str
    type: str
    points: float
    max_points: float
    passed: bool
    message: str
    visibility: Visibility = "visible"
    plot: dict[str, Any] | None = None
    details: dict[str, Any] = field(default_factory=dict)
    elapsed: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Report:
    """All checks of one submission to one exercise.

    ``load_error`` is set when the file could not be loaded at all (syntax
    error, exception at import, time-out); every check then fails with it.
    ``variant`` holds the numbers of an exercise with variants that it was
    graded against (:mod:`app.grading.variants`; None for other exercises).
    """

    exercise_id: str
    title: str
    checks: tuple[CheckResult, ...]
    execution_time: float = 0.0
    load_error: str | None = None
    variant: dict[str, float] | None = None

    @property
    def score(self) -> float:
        return round(sum(c.points for c in self.checks), 6)

    @property
    def max_score(self) -> float:
        return round(sum(c.max_points for c in self.checks), 6)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def for_student(self, after_due_date: bool = False) -> "Report":
        """The report with hidden details removed.

        Hidden checks keep their name, points and pass/fail but lose their
        message, plot and details (which could reveal hidden parameters);
        ``after_due_date`` checks are treated the same way until
        ``after_due_date`` is True.
        """
        out = []
        for c in self.checks:
            if c.visibility == "hidden" or (c.visibility == "after_due_date" and not after_due_date):
                note = "hidden test" if c.visibility == "hidden" else "details shown after the due date"
                c = replace(c, message=f"{'passed' if c.passed else 'failed'} ({note})", plot=None, details={})
            out.append(c)
        return replace(self, checks=tuple(out))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Report":
        """The report back from its :meth:`to_dict` form (as stored); unknown check fields are ignored."""
        fields = CheckResult.__dataclass_fields__
        checks = tuple(CheckResult(**{k: v for k, v in c.items() if k in fields}) for c in d.get("checks", []))
        return cls(d["exercise_id"], d.get("title", ""), checks, float(d.get("execution_time") or 0.0),
                   d.get("load_error"), d.get("variant"))

    def to_dict(self) -> dict[str, Any]:
        out = {"exercise_id": self.exercise_id, "title": self.title, "score": self.score,
               "max_score": self.max_score, "execution_time": self.execution_time,
               "load_error": self.load_error, "checks": [c.to_dict() for c in self.checks]}
        if self.variant is not None:  # only exercises with variants carry the key
            out["variant"] = dict(self.variant)
        return out

    def variant_label(self) -> str:
        """The numbers graded against as one line (``"m = 3, g0 = -9"``), or "" without a variant."""
        from app.grading.variants import variant_label  # (the one formatting of a variant)

        return variant_label(self.variant or {})

    def load_problem(self) -> str:
        """Why the file could not be used, as one sentence (``load_error`` capitalised), or ""."""
        e = (self.load_error or "").strip()
        return e[:1].upper() + e[1:] if e else ""

    def to_text(self) -> str:
        """A plain-text summary for the command line."""
        lines = [f"{self.exercise_id}: {self.title}", f"score {self.score:g} / {self.max_score:g}"
                 f"  ({self.execution_time:.1f} s)"]
        if self.variant is not None:
            lines.append("  numbers: " + self.variant_label())
        if self.load_error:
            lines.append(f"  {self.load_problem()}")
        for c in self.checks:
            mark = "PASS" if c.passed else "FAIL"
            vis = "" if c.visibility == "visible" else f" [{c.visibility}]"
            lines.append(f"  [{mark}] {c.name}{vis}: {c.points:g}/{c.max_points:g}")
            for msg_line in c.message.splitlines():
                lines.append(f"         {msg_line}")
        return "\n".join(lines)
