"""Assignments: which exercises are due when, the late policy and the submission limit.

Late penalties and due-date visibility are computed when read, from the stored submission time and
the assignment's current settings, with the context's clock, so an instructor who moves a due date
changes every affected grade consistently.

Late policy: a submission ``d`` days after the due date (``d`` rounded up to whole days) loses
``per_day x min(d, max_days)`` of the exercise's maximum score (``max_days`` null: no cap), never
more than its raw score.

The module functions take an open database session: the catalog, the gradings and the gradebook
read an exercise's assignment inside their own transactions.
"""

from __future__ import annotations

import math
from typing import Any, Optional

from sqlalchemy import delete, func, select
from sqlalchemy.exc import IntegrityError

from app.course.context import CourseContext, CourseError, Principal, iso_utc, not_found
from app.grading import list_exercises
from app.store.course_models import AssignmentRow, SubmissionRow

__all__ = ["AssignmentService", "late_penalty", "assignments_in", "assignment_of", "past_due", "submission_count",
           "check_submission_limit", "assignment_dict", "student_assignment_view", "DAY_S"]

DAY_S = 86_400.0


def late_penalty(submitted_at: float, score: float, max_score: float, assignment: Optional[AssignmentRow]
                 ) -> tuple[bool, float, int]:
    """``(late, penalty points, days late counted)`` of a submission under an assignment's policy."""
    if assignment is None or submitted_at <= assignment.due_at:
        return False, 0.0, 0
    days = math.ceil((submitted_at - assignment.due_at) / DAY_S)
    counted = days if assignment.late_max_days is None else min(days, assignment.late_max_days)
    penalty = min(max(score, 0.0), assignment.late_per_day * counted * max_score)
    return True, round(penalty, 6), counted


def assignments_in(s: Any) -> list[AssignmentRow]:
    """Every assignment, oldest first (the first one an exercise is in is the one that counts for it)."""
    return list(s.scalars(select(AssignmentRow).order_by(AssignmentRow.created_at, AssignmentRow.id)))


def assignment_of(s: Any, exercise_id: str) -> Optional[AssignmentRow]:
    """The (first) assignment an exercise belongs to, or None."""
    for a in assignments_in(s):
        if exercise_id in (a.exercises or []):
            return a
    return None


def past_due(a: Optional[AssignmentRow], now: float) -> bool:
    """Whether ``a``'s due date has passed at ``now`` (False without an assignment)."""
    return a is not None and now >= a.due_at


def submission_count(s: Any, student_id: Optional[str], exercise_id: str) -> int:
    """How many submissions of ``exercise_id`` a student has made."""
    return s.scalar(select(func.count()).select_from(SubmissionRow).where(
        SubmissionRow.student_id == student_id, SubmissionRow.exercise_id == exercise_id)) or 0


def check_submission_limit(s: Any, a: Optional[AssignmentRow], student_id: Optional[str], exercise_id: str) -> None:
    """409 when the student has used up ``a``'s submission limit for the exercise."""
    if a is not None and a.submission_limit is not None:
        if submission_count(s, student_id, exercise_id) >= a.submission_limit:
            raise CourseError(409, ("path", "exercise_id"),
                              f"the submission limit of {a.submission_limit} for {exercise_id} in assignment "
                              f"{a.id!r} has been reached", "conflict")


def assignment_dict(a: AssignmentRow) -> dict[str, Any]:
    """An assignment as the instructor's endpoints show it."""
    return {"id": a.id, "title": a.title, "exercises": list(a.exercises or []), "due_at": iso_utc(a.due_at),
            "late_policy": {"per_day": a.late_per_day, "max_days": a.late_max_days},
            "submission_limit": a.submission_limit, "counts": a.counts, "variants": bool(a.variants)}


def student_assignment_view(s: Any, a: AssignmentRow, exercise_id: str, p: Principal) -> dict[str, Any]:
    """An exercise's assignment as its page shows it: no exercise list, the caller's submissions left."""
    left = None
    if a.submission_limit is not None:
        used = submission_count(s, p.student_id, exercise_id) if p.is_student else 0
        left = max(0, a.submission_limit - used)
    view = assignment_dict(a)
    del view["exercises"]
    return {**view, "submissions_left": left}


class AssignmentService:
    """The instructor's assignments: list, create, change, delete.

    Parameters
    ----------
    ctx
        The shared course state.
    """

    def __init__(self, ctx: CourseContext):
        self.ctx = ctx

    def list_assignments(self) -> list[dict[str, Any]]:
        """Every assignment, oldest first."""
        with self.ctx.db()() as s:
            return [assignment_dict(a) for a in assignments_in(s)]

    @staticmethod
    def _validate_exercises(ids: list[str]) -> None:
        known = set(list_exercises())
        bad = [e for e in ids if e not in known]
        if bad:
            raise CourseError(422, ("body", "exercises"),
                              f"unknown exercise(s) {bad}; gradable exercises: {', '.join(sorted(known))}")

    def create_assignment(self, data: dict[str, Any]) -> dict[str, Any]:
        """A new assignment from the columns of ``data``; 409 when its id exists, 422 for unknown exercises."""
        self._validate_exercises(data["exercises"])
        with self.ctx.db()() as s:
            if s.get(AssignmentRow, data["id"]) is not None:
                raise CourseError(409, ("body", "id"), f"assignment {data['id']!r} exists; PATCH it", "conflict")
        row = AssignmentRow(id=data["id"], title=data["title"], exercises=list(data["exercises"]),
                            due_at=data["due_at"], late_per_day=data["late_per_day"],
                            late_max_days=data["late_max_days"], submission_limit=data["submission_limit"],
                            counts=data["counts"], variants=bool(data.get("variants", False)),
                            created_at=self.ctx.clock())
        try:
            with self.ctx.db().begin() as s:
                s.add(row)
        except IntegrityError:  # created meanwhile by a parallel request
            raise CourseError(409, ("body", "id"), f"assignment {data['id']!r} exists; PATCH it", "conflict") from None
        return assignment_dict(row)

    def update_assignment(self, assignment_id: str, changes: dict[str, Any]) -> dict[str, Any]:
        """Set the columns of ``changes``; 404 for an unknown assignment."""
        if "exercises" in changes:
            self._validate_exercises(changes["exercises"])
        with self.ctx.db().begin() as s:
            row = s.get(AssignmentRow, assignment_id)
            if row is None:
                raise not_found(("path", "assignment_id"), f"no assignment {assignment_id!r}")
            for k, v in changes.items():
                setattr(row, k, list(v) if k == "exercises" else v)
            s.flush()
            return assignment_dict(row)

    def delete_assignment(self, assignment_id: str) -> None:
        """Delete an assignment (its submissions stay); 404 for an unknown one."""
        with self.ctx.db().begin() as s:
            if s.execute(delete(AssignmentRow).where(AssignmentRow.id == assignment_id)).rowcount != 1:
                raise not_found(("path", "assignment_id"), f"no assignment {assignment_id!r}")
