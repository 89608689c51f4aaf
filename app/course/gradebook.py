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
from app.grading.variants import variant_label
from app.spreadsheet import write_csv
from app.store.course_models import AssignmentRow, StudentRow, SubmissionRow

__all__ = ["GradebookService", "counted_submission", "FIELD_LABELS"]

#: Readable names of the per-assignment columns (:data:`GRADEBOOK_FIELDS` after the first four).
FIELD_LABELS = {"raw_score": "raw score", "late_submission_penalty": "late penalty", "score": "score",
                "max_score": "max score"}


def _points(x: float) -> str:
    """``12 pts`` (``12.5 pts``; ``1 pt``)."""
    text = f"{x:g}"
    return f"{text} pt" if text == "1" else f"{text} pts"


def counted_submission(subs: list[Any], a: Optional[AssignmentRow]) -> Optional[tuple[Any, float]]:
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
        """``{"columns", "labels", "rows"}``: one row per student: per assignment raw_score,
        late_submission_penalty, score, max_score; per exercise the counted score; and the total.

        A cell with nothing submitted is None (blank in the CSV, as Gradescope and PrairieLearn leave it), not 0:
        an exercise nobody handed in, and an assignment's scores when none of its exercises was handed in (its
        max_score stays). ``labels`` gives each column a header for people ("HW 1 – score (26 pts)",
        "Ex. 10.10 (12 pts)"); the CSV keeps the column names, which imports key on.
        """
        self.jobs.sync_jobs()
        with self.ctx.db()() as s:
            assignments = assignments_in(s)
            students = {r.student_id: r for r in s.scalars(select(StudentRow))}
            subs: dict[tuple[str, str], list[Any]] = {}
            # Only the columns the grades need: sources and reports stay in the database.
            for r in s.execute(select(SubmissionRow.id, SubmissionRow.student_id, SubmissionRow.exercise_id,
                                      SubmissionRow.submitted_at, SubmissionRow.score, SubmissionRow.max_score,
                                      SubmissionRow.variant)):
                subs.setdefault((r.student_id, r.exercise_id), []).append(r)
        known = {e: load_exercise(e) for e in list_exercises()}
        max_of = {e: ex.max_score for e, ex in known.items()}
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
        labels = {"student_id": "Student", "last_name": "Last name", "first_name": "First name", "email": "Email"}
        for a in assignments:
            pts = _points(sum(max_of.get(e, 0.0) for e in a.exercises))
            for f in GRADEBOOK_FIELDS[4:]:
                columns.append(f"{a.id}:{f}")
                labels[f"{a.id}:{f}"] = f"{a.title or a.id} – {FIELD_LABELS.get(f, f)}" + (
                    f" ({pts})" if f == "score" else "")
        # an exercise someone was graded on with their own numbers gets a column saying which (issue 15)
        varied = {x for (_, x), rs in subs.items() if any(r.variant for r in rs)}
        for e in exercises:
            columns += [e] + ([f"{e}:variant"] if e in varied else [])
        columns += ["total"]
        for e in exercises:
            ex = known.get(e)
            name = (f"Ex. {ex.meta.number}" if ex is not None and ex.meta.number
                    else ex.meta.title if ex is not None else e)
            labels[e] = f"{name} ({_points(max_of[e])})" if e in max_of else name
            if e in varied:
                labels[f"{e}:variant"] = f"{name} – numbers"
        labels["total"] = "Total"
        rows = []
        for sid in ids:
            st = students.get(sid)
            row: dict[str, Any] = {"student_id": sid, "last_name": st.last_name if st else "",
                                   "first_name": st.first_name if st else "", "email": st.email if st else ""}
            for a in assignments:
                raw = pen = mx = 0.0
                handed_in = False
                for e in a.exercises:
                    got = counted_submission(subs.get((sid, e), []), a)
                    if got is None:
                        mx += max_of.get(e, 0.0)
                    else:
                        handed_in = True
                        raw, pen, mx = raw + got[0].score, pen + got[1], mx + got[0].max_score
                row[f"{a.id}:raw_score"] = round(raw, 6) if handed_in else None
                row[f"{a.id}:late_submission_penalty"] = round(pen, 6) if handed_in else None
                row[f"{a.id}:score"] = round(max(0.0, raw - pen), 6) if handed_in else None
                row[f"{a.id}:max_score"] = round(mx, 6)
            total = 0.0
            for e in exercises:
                got = counted_submission(subs.get((sid, e), []), primary.get(e))
                val = None if got is None else round(max(0.0, got[0].score - got[1]), 6)
                row[e] = val
                if e in varied:
                    row[f"{e}:variant"] = variant_label(got[0].variant) if got is not None and got[0].variant else None
                total += val or 0.0
            row["total"] = round(total, 6)
            rows.append(row)
        return {"columns": columns, "labels": labels, "rows": rows}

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
