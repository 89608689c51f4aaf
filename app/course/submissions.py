"""Stored submissions: the owner's and the instructor's views, exports, and the similarity report.

A submission's late penalty is computed when it is read (:func:`app.course.assignments.late_penalty`).
Its owner sees the student view of its report (:func:`app.course.visibility.student_report`), the
instructor the full report; anyone else is answered "not found", so ids cannot be probed.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select

from app.course import similarity
from app.course.assignments import assignment_of, late_penalty, past_due
from app.course.batch_jobs import BatchJobService
from app.course.catalog import find_exercise
from app.course.context import CourseContext, CourseError, Principal, iso_utc, not_found
from app.course.visibility import student_report, with_error_lines
from app.grading import Report
from app.grading.export import to_gradescope, to_prairielearn
from app.grading.variants import variant_label
from app.store.course_models import StudentRow, SubmissionRow

__all__ = ["SubmissionService"]


def _unknown_submission(submission_id: str) -> CourseError:
    return not_found(("path", "submission_id"), f"no submission {submission_id!r}")


class SubmissionService:
    """Reading the recorded submissions.

    Parameters
    ----------
    ctx
        The shared course state.
    jobs
        The batch and regrade jobs, whose finished items are recorded before a similarity report.
    """

    def __init__(self, ctx: CourseContext, jobs: BatchJobService):
        self.ctx = ctx
        self.jobs = jobs

    def _view(self, s: Any, row: SubmissionRow, full: bool, with_source: bool = True) -> dict[str, Any]:
        a = assignment_of(s, row.exercise_id)
        late, penalty, days = late_penalty(row.submitted_at, row.score, row.max_score, a)
        out = {"id": row.id, "exercise_id": row.exercise_id, "student_id": row.student_id,
               "submitted_at": iso_utc(row.submitted_at), "late": late, "days_late": days, "penalty": penalty,
               "raw_score": row.score, "score": round(max(0.0, row.score - penalty), 6),
               "max_score": row.max_score, "origin": row.origin, "assignment_id": a.id if a is not None else None,
               # the student's own numbers (issue 15): to its owner and the instructor only, like the rest
               "variant": ({"values": dict(row.variant), "label": variant_label(row.variant)} if row.variant
                           else None)}
        if with_source:
            report = Report.from_dict(row.report)
            out["source"] = row.source
            out["report"] = (with_error_lines(report.to_dict()) if full
                             else student_report(report, past_due(a, self.ctx.clock())))
        return out

    def get_submission(self, submission_id: str, p: Principal) -> dict[str, Any]:
        """One submission: its owner sees the student view, the instructor the full report; others 404.

        ``p`` is signed in (the route's dependency answers anonymous callers with 401).
        """
        with self.ctx.db()() as s:
            row = s.get(SubmissionRow, submission_id)
            if row is None or not (p.is_instructor or row.student_id == p.student_id):
                # The same answer for "not yours" and "does not exist": ids cannot be probed.
                raise _unknown_submission(submission_id)
            return self._view(s, row, full=p.is_instructor)

    def own_submissions(self, exercise_id: str, p: Principal) -> list[dict[str, Any]]:
        """The caller's submissions of an exercise, newest first, without sources (the instructor has none)."""
        find_exercise(exercise_id)
        if not p.is_student:
            return []
        with self.ctx.db()() as s:
            rows = s.scalars(select(SubmissionRow).where(SubmissionRow.student_id == p.student_id,
                                                         SubmissionRow.exercise_id == exercise_id)
                             .order_by(SubmissionRow.submitted_at.desc())).all()
            return [self._view(s, r, full=False, with_source=False) for r in rows]

    def student_submissions(self, student_id: str) -> list[dict[str, Any]]:
        """Every submission of a student with full reports, newest first (for the instructor)."""
        with self.ctx.db()() as s:
            known = s.get(StudentRow, student_id) is not None or s.scalar(
                select(func.count()).select_from(SubmissionRow).where(SubmissionRow.student_id == student_id))
            if not known:
                raise not_found(("path", "student_id"), f"no student {student_id!r}")
            rows = s.scalars(select(SubmissionRow).where(SubmissionRow.student_id == student_id)
                             .order_by(SubmissionRow.submitted_at.desc())).all()
            return [self._view(s, r, full=True) for r in rows]

    def export_submission(self, submission_id: str, fmt: str) -> dict[str, Any]:
        """A submission's report as Gradescope or PrairieLearn results (``fmt``)."""
        with self.ctx.db()() as s:
            row = s.get(SubmissionRow, submission_id)
            if row is None:
                raise _unknown_submission(submission_id)
            report = Report.from_dict(row.report)
        if fmt == "gradescope":
            return to_gradescope(report)
        if fmt == "prairielearn":
            return to_prairielearn(report)
        raise CourseError(422, ("query", "format"), f"format must be gradescope or prairielearn, got {fmt!r}")

    def similarity(self, exercise_id: str, threshold: float) -> dict[str, Any]:
        """Near-identical pairs among the students' latest submissions of an exercise."""
        ex = find_exercise(exercise_id, ("query", "exercise"))
        self.jobs.sync_jobs()
        with self.ctx.db()() as s:
            rows = s.scalars(select(SubmissionRow).where(SubmissionRow.exercise_id == exercise_id)
                             .order_by(SubmissionRow.submitted_at)).all()
        latest = {r.student_id: r for r in rows}  # the last one per student wins
        sources = {r.id: r.source for r in latest.values()}
        who = {r.id: r.student_id for r in latest.values()}
        numbers = {r.id: r.variant or None for r in latest.values()}
        pairs = similarity.similarity_pairs(sources, threshold=threshold, starter=ex.starter())
        out = []
        for a, b, sim in pairs:
            # The same code for different numbers (issue 15): one of them at least answers someone else's
            # exercise, the mark of a copied answer.
            differ = numbers[a] is not None and numbers[b] is not None and numbers[a] != numbers[b]
            out.append({"a": {"submission_id": a, "student_id": who[a], "variant": numbers[a]},
                        "b": {"submission_id": b, "student_id": who[b], "variant": numbers[b]},
                        "similarity": round(float(sim), 4), "different_numbers": differ,
                        "flag": ("the same code handed in for different numbers" if differ and sim >= 0.999
                                 else "similar code for different numbers" if differ else None)})
        return {"exercise_id": exercise_id, "threshold": threshold, "compared": len(sources), "pairs": out}
