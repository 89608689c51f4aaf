"""The gradebook: one row per student with the counted score of every assignment and exercise, and its CSV.

Per assignment the submission that counts is the best (after late penalty; the earliest of equals)
or the last one, as the assignment says; its penalty is computed when read
(:func:`app.course.assignments.late_penalty`).
"""

from __future__ import annotations

from typing import Any, Optional

from sqlalchemy import select

from app.course.assignments import assignments_in, late_penalty
from app.course.batch_jobs import BatchJobService
from app.course.context import CourseContext, not_found
from app.grading import list_exercises, load_exercise
from app.grading.export import GRADEBOOK_FIELDS, write_gradebook
from app.spreadsheet import write_csv
from app.store.course_models import AssignmentRow, StudentRow, SubmissionRow

__all__ = ["GradebookService"]


def _counted(subs: list[Any], a: Optional[AssignmentRow]) -> Optional[tuple[Any, float]]:
    """The submission that counts (best or last under ``a``) and its penalty; None if there is none."""
    if not subs:
        return None
    scored = [(r, late_penalty(r.submitted_at, r.score, r.max_score, a)[1]) for r in subs]
    if a is not None and a.counts == "last":
        return max(scored, key=lambda rp: (rp[0].submitted_at, rp[0].id))
    # Best: the highest score after penalty; the earliest of equals.
    return max(scored, key=lambda rp: (rp[0].score - rp[1], -rp[0].submitted_at))


class GradebookService:
    """The instructor's gradebook.

    Parameters
    ----------
    ctx
        The shared course state.
    jobs
        The batch and regrade jobs, whose finished items are recorded before the grades are computed.
    """

    def __init__(self, ctx: CourseContext, jobs: BatchJobService):
        self.ctx = ctx
        self.jobs = jobs

    def table(self) -> dict[str, Any]:
        """``{"columns", "rows"}``: one row per student: per assignment raw_score, late_submission_penalty,
        score, max_score; per exercise the counted score; and the total."""
        self.jobs.sync_jobs()
        with self.ctx.db()() as s:
            assignments = assignments_in(s)
            students = {r.student_id: r for r in s.scalars(select(StudentRow))}
            subs: dict[tuple[str, str], list[Any]] = {}
            # Only the columns the grades need: sources and reports stay in the database.
            for r in s.execute(select(SubmissionRow.id, SubmissionRow.student_id, SubmissionRow.exercise_id,
                                      SubmissionRow.submitted_at, SubmissionRow.score, SubmissionRow.max_score)):
                subs.setdefault((r.student_id, r.exercise_id), []).append(r)
        max_of = {e: load_exercise(e).max_score for e in list_exercises()}
        exercises: list[str] = []
        for a in assignments:
            exercises += [e for e in a.exercises if e not in exercises]
        exercises += sorted({e for _, e in subs} - set(exercises))
        primary = {}
        for a in assignments:
            for e in a.exercises:
                primary.setdefault(e, a)
        ids = sorted(set(students) | {sid for sid, _ in subs})
        columns = list(GRADEBOOK_FIELDS[:4])
        for a in assignments:
            columns += [f"{a.id}:{f}" for f in GRADEBOOK_FIELDS[4:]]
        columns += exercises + ["total"]
        rows = []
        for sid in ids:
            st = students.get(sid)
            row: dict[str, Any] = {"student_id": sid, "last_name": st.last_name if st else "",
                                   "first_name": st.first_name if st else "", "email": st.email if st else ""}
            for a in assignments:
                raw = pen = mx = 0.0
                for e in a.exercises:
                    got = _counted(subs.get((sid, e), []), a)
                    if got is None:
                        mx += max_of.get(e, 0.0)
                    else:
                        raw, pen, mx = raw + got[0].score, pen + got[1], mx + got[0].max_score
                row[f"{a.id}:raw_score"] = round(raw, 6)
                row[f"{a.id}:late_submission_penalty"] = round(pen, 6)
                row[f"{a.id}:score"] = round(max(0.0, raw - pen), 6)
                row[f"{a.id}:max_score"] = round(mx, 6)
            total = 0.0
            for e in exercises:
                got = _counted(subs.get((sid, e), []), primary.get(e))
                val = 0.0 if got is None else round(max(0.0, got[0].score - got[1]), 6)
                row[e] = val
                total += val
            row["total"] = round(total, 6)
            rows.append(row)
        return {"columns": columns, "rows": rows}

    def csv(self, assignment_id: Optional[str] = None) -> str:
        """The gradebook as CSV; with ``assignment_id`` exactly the columns of :data:`GRADEBOOK_FIELDS`."""
        book = self.table()
        if assignment_id is not None:
            if f"{assignment_id}:score" not in book["columns"]:
                raise not_found(("query", "assignment"), f"no assignment {assignment_id!r}")
            return write_gradebook({**{k: r[k] for k in GRADEBOOK_FIELDS[:4]},
                                    **{f: r[f"{assignment_id}:{f}"] for f in GRADEBOOK_FIELDS[4:]}}
                                   for r in book["rows"])
        cols = book["columns"]
        return write_csv(cols, ([r.get(c, "") for c in cols] for r in book["rows"]))
