"""What a student may see of an exercise's checks and of a report.

A check is ``visible``, ``hidden`` (never shown to a student) or ``after_due_date`` (shown once the
assignment's due date has passed). A check the student may not see yet loses its name too ("hidden
check 2"): names such as "closed loop on another trajectory" hint at the hidden scenario.
"""

from __future__ import annotations

import re
from typing import Any, Iterable, Optional

from app.grading import Report

__all__ = ["shown_to_student", "display_names", "student_report", "error_line", "with_error_lines"]

_LINE = re.compile(r"\bline (\d+)\b")


def shown_to_student(visibility: str, after_due_date: bool) -> bool:
    """Whether a student may see a check of this visibility (``after_due_date``: the due date has passed)."""
    return visibility == "visible" or (visibility == "after_due_date" and after_due_date)


def _hidden_name(visibility: str, n: int) -> str:
    return f"hidden check {n}" if visibility == "hidden" else f"check shown after the due date ({n})"


def display_names(checks: Iterable[Any], after_due_date: bool) -> dict[str, str]:
    """Check name -> the name the student may see (as :func:`student_report` renames hidden checks)."""
    out, n = {}, 0
    for c in checks:
        if shown_to_student(c.visibility, after_due_date):
            out[c.name] = c.name
        else:
            n += 1
            out[c.name] = _hidden_name(c.visibility, n)
    return out


def error_line(message: str) -> Optional[int]:
    """The line of the student's file a check message refers to ("... (line 12)"), else None."""
    m = _LINE.search(message or "")
    return int(m.group(1)) if m else None


def with_error_lines(report: dict[str, Any]) -> dict[str, Any]:
    """``report`` (a report's dict) with ``error_line`` set on every check, in place."""
    for c in report.get("checks", []):
        c["error_line"] = error_line(c.get("message", ""))
    return report


def student_report(report: Report, after_due_date: bool) -> dict[str, Any]:
    """The student's view of a report as a dict, with ``error_line`` per check.

    On top of :meth:`Report.for_student` (hidden checks lose message, plot and
    details), a check the student may not know yet also loses its name and type
    ("hidden check 2"), and the exercise page lists hidden checks only by count.
    """
    d = report.for_student(after_due_date=after_due_date).to_dict()
    n = 0
    for c in d["checks"]:
        if not shown_to_student(c["visibility"], after_due_date):
            n += 1
            c["name"] = _hidden_name(c["visibility"], n)
            c["type"], c["elapsed"] = "hidden", 0.0
    return with_error_lines(d)
