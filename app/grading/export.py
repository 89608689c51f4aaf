"""Reports in the formats that course platforms import.

* :func:`to_gradescope` -- the ``results.json`` of a Gradescope autograder;
* :func:`to_prairielearn` -- PrairieLearn's external-grader ``results.json``;
* :func:`gradebook_row` / :func:`write_gradebook` -- one CSV row per student.

Gradescope hides "hidden" and "after_due_date" tests from students itself,
so it receives the full messages. PrairieLearn has no per-test visibility,
so it receives the student view (:meth:`Report.for_student`).
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping

from app.grading.report import Report
from app.spreadsheet import write_csv

__all__ = ["to_gradescope", "to_prairielearn", "GRADEBOOK_FIELDS", "gradebook_row", "write_gradebook"]

#: Columns of the gradebook CSV.
GRADEBOOK_FIELDS = ["student_id", "last_name", "first_name", "email", "raw_score", "late_submission_penalty",
                    "score", "max_score"]


def to_gradescope(report: Report) -> dict[str, Any]:
    """Gradescope ``results.json``: score, max_score, execution_time, output and tests[]."""
    tests = []
    for i, c in enumerate(report.checks, 1):
        tests.append({"name": c.name, "number": str(i), "score": c.points, "max_score": c.max_points,
                      "status": "passed" if c.passed else "failed", "output": c.message,
                      "output_format": "text", "tags": [c.type], "visibility": c.visibility})
    summary = f"{report.title}: {report.score:g} / {report.max_score:g}"
    if report.load_error:
        summary += f"\n{report.load_problem()}"
    return {"score": report.score, "max_score": report.max_score, "execution_time": report.execution_time,
            "output": summary, "output_format": "text", "visibility": "visible", "stdout_visibility": "hidden",
            "tests": tests}


def to_prairielearn(report: Report) -> dict[str, Any]:
    """PrairieLearn results: gradable, score in [0, 1], message, output and tests[] (student view).

    A submission that cannot be loaded is still ``gradable`` (it is the
    student's error and scores 0); ``gradable: false`` is for grader faults.
    """
    view = report.for_student()
    score = view.score / view.max_score if view.max_score > 0 else 0.0
    tests = [{"name": c.name, "description": c.type, "points": c.points, "max_points": c.max_points,
              "message": c.message, "output": ""} for c in view.checks]
    message = (view.load_problem() if view.load_error
               else f"{view.score:g} / {view.max_score:g} points")
    return {"gradable": True, "score": min(1.0, max(0.0, score)), "message": message,
            "output": view.to_text(), "tests": tests}


def gradebook_row(report: Report, student: Mapping[str, str], late_penalty: float = 0.0) -> dict[str, Any]:
    """One gradebook row; ``student`` gives student_id, last_name, first_name and email."""
    missing = [k for k in GRADEBOOK_FIELDS[:4] if k not in student]
    if missing:
        raise ValueError(f"student is missing {', '.join(missing)}")
    if not 0.0 <= late_penalty <= report.max_score:
        raise ValueError(f"late_penalty must be in [0, {report.max_score:g}], got {late_penalty}")
    return {**{k: student[k] for k in GRADEBOOK_FIELDS[:4]}, "raw_score": report.score,
            "late_submission_penalty": late_penalty, "score": round(max(0.0, report.score - late_penalty), 6),
            "max_score": report.max_score}


def write_gradebook(rows: Iterable[Mapping[str, Any]]) -> str:
    """The rows as CSV text with the :data:`GRADEBOOK_FIELDS` header (formula-like text neutralised)."""
    return write_csv(GRADEBOOK_FIELDS, ([r.get(f, "") for f in GRADEBOOK_FIELDS] for r in rows))
