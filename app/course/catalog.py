"""The exercise catalog: the list grouped by section, one exercise's page, and looking an exercise up.

Open to anyone; a signed-in student also sees their own status per exercise, and the checks listed on
an exercise's page are those the caller may know about (:mod:`app.course.visibility`).
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any, Mapping, Optional

from sqlalchemy import select

from app.course.assignments import assignment_of, past_due, student_assignment_view
from app.course.context import CourseContext, CourseError, Principal, not_found
from app.course.render import render_statement
from app.course.variants import playground_link, variant_values
from app.course.visibility import shown_to_student
from app.grading import Exercise, ExerciseNotFound, list_exercises, load_exercise
from app.store.course_models import SubmissionRow

__all__ = ["CatalogService", "find_exercise", "exercise_for", "SECTION_TITLES"]

log = logging.getLogger("app.course")

#: Titles of the chapter's sections (Craig, ch. 10), for grouping the exercise list.
SECTION_TITLES = {
    "10.1": "Introduction", "10.2": "Nonlinear and time-varying systems",
    "10.3": "Multi-input, multi-output control systems", "10.4": "The control problem for manipulators",
    "10.5": "Practical considerations", "10.6": "Current industrial-robot control systems",
    "10.7": "Lyapunov stability analysis", "10.8": "Cartesian-based control systems", "10.9": "Adaptive control",
}

# An exercise id as a folder name: anything else is unknown without touching the file system.
_SAFE_ID = re.compile(r"^[A-Za-z0-9_]{1,64}$")


def _examples_module() -> Any:
    # the worked examples are optional: the exercises work without them
    try:
        from app.grading import examples
    except ImportError:
        return None
    return examples


def _known_ids() -> list[str]:
    ex = _examples_module()
    return list_exercises() + (ex.list_examples() if ex is not None else [])


def find_exercise(exercise_id: str, loc: tuple[Any, ...] = ("path", "exercise_id"),
                  variant: Optional[Mapping[str, Any]] = None) -> Exercise:
    """The gradable exercise ``exercise_id`` with a variant's numbers; 404 at ``loc`` naming the known ids
    when there is none.

    Parameters
    ----------
    exercise_id
        The id as the client sent it (only ``[A-Za-z0-9_]`` ids are looked up).
    loc
        Where the id was sent, for the error.
    variant
        The numbers to load it with (:mod:`app.course.variants`); None: the book's. Numbers that no longer
        fit the exercise (stored before its ``[variants]`` changed) are a 409 naming it, not a 500.
    """
    try:
        if not _SAFE_ID.match(exercise_id):
            raise ExerciseNotFound(exercise_id)
        return load_exercise(exercise_id) if not variant else load_exercise(exercise_id, variant=dict(variant))
    except ExerciseNotFound:
        raise not_found(loc, f"no exercise {exercise_id!r}; known: {', '.join(_known_ids())}") from None
    except ValueError as exc:
        if not variant:
            raise
        raise CourseError(409, loc, f"{exercise_id}: these numbers no longer fit the exercise: {exc}",
                          "conflict") from None


def exercise_for(ctx: CourseContext, a: Any, exercise_id: str, student_id: Optional[str]) -> Exercise:
    """``exercise_id`` with the student's numbers under assignment ``a`` (the book's where
    :func:`app.course.variants.variant_values` is None: no student, no variants, no variant parameters)."""
    return find_exercise(exercise_id, variant=variant_values(ctx, a, exercise_id, student_id))


def _num_key(number: str) -> tuple:
    parts = re.findall(r"\d+", number or "")
    return tuple(int(x) for x in parts) if parts else (10_000,)


def _diagram(folder: Any) -> Optional[str]:
    if folder is None:
        return None
    path = Path(folder) / "diagram.svg"
    return path.read_text() if path.is_file() else None


class CatalogService:
    """The exercise list and pages.

    Parameters
    ----------
    ctx
        The shared course state (the database for a student's status, the clock for due dates).
    """

    def __init__(self, ctx: CourseContext):
        self.ctx = ctx

    def listing(self, p: Principal) -> dict[str, Any]:
        """The exercise list grouped by section; a student's own status per item."""
        items: list[dict[str, Any]] = []
        for eid in list_exercises():
            ex = load_exercise(eid)
            kind = "programming" if eid == "programming_exercise" else ex.meta.kind
            items.append({"id": eid, "number": ex.meta.number, "title": ex.meta.title, "section": ex.meta.section,
                          "kind": kind, "max_score": ex.max_score, "status": None})
        exm = _examples_module()
        if exm is not None:
            for eid in exm.list_examples():
                try:
                    meta = exm.load_example(eid).meta
                except Exception:  # noqa: BLE001 - a broken example must not hide the list
                    log.exception("example %s could not be loaded", eid)
                    continue
                items.append({"id": eid, "number": meta.number, "title": meta.title, "section": meta.section,
                              "kind": "example", "max_score": None, "status": None})
        if p.is_student:
            self._add_status(items, p.student_id)
        sections: dict[str, list[dict[str, Any]]] = {}
        kind_order = {"example": 0, "exercise": 1, "programming": 2}
        for it in sorted(items, key=lambda i: (_num_key(i["section"]), kind_order.get(i["kind"], 1),
                                               _num_key(i["number"]))):
            sections.setdefault(it.pop("section"), []).append(it)
        return {"sections": [{"number": sec, "title": SECTION_TITLES.get(sec, ""), "items": its}
                             for sec, its in sorted(sections.items(), key=lambda kv: _num_key(kv[0]))]}

    def _add_status(self, items: list[dict[str, Any]], student_id: Optional[str]) -> None:
        """Set each item's ``status`` (attempts, best and last score) from the student's submissions."""
        with self.ctx.db()() as s:
            rows = s.execute(select(SubmissionRow.exercise_id, SubmissionRow.score, SubmissionRow.submitted_at)
                             .where(SubmissionRow.student_id == student_id)
                             .order_by(SubmissionRow.submitted_at)).all()
        by_ex: dict[str, list[float]] = {}
        for eid, score, _ in rows:
            by_ex.setdefault(eid, []).append(score)
        for it in items:
            scores = by_ex.get(it["id"])
            if scores:
                it["status"] = {"attempts": len(scores), "best_score": max(scores), "last_score": scores[-1]}

    def exercise_detail(self, exercise_id: str, p: Principal) -> dict[str, Any]:
        """Statement (HTML + MathML), starter, required functions and the checks the caller may know about."""
        exm = _examples_module()
        if exm is not None and _SAFE_ID.match(exercise_id) and exercise_id in exm.list_examples():
            e = exm.load_example(exercise_id)
            m = e.meta
            return {"id": m.id, "number": m.number, "title": m.title, "section": m.section, "kind": "example",
                    "statement_html": render_statement(e.statement()), "starter": "", "functions": [],
                    "checks": [], "hidden": {"count": 0, "points": 0.0}, "max_score": 0.0,
                    "scenario": e.scenario(), "assignment": None,
                    "diagram_svg": _diagram(getattr(e, "folder", None)), "variant": None, "playground_url": None}
        find_exercise(exercise_id)  # 404 before the database is asked
        with self.ctx.db()() as s:
            a = assignment_of(s, exercise_id)
            assignment = student_assignment_view(s, a, exercise_id, p) if a is not None else None
        # a student of a variant assignment sees their own numbers; everyone else the book's
        values = variant_values(self.ctx, a, exercise_id, p.student_id if p.is_student else None)
        ex = find_exercise(exercise_id, variant=values)
        due = past_due(a, self.ctx.clock()) or p.is_instructor
        shown, hidden_n, hidden_pts = [], 0, 0.0
        for c in ex.checks:
            if shown_to_student(c.visibility, due) or p.is_instructor:
                shown.append({"name": c.name, "points": float(c.points), "visibility": c.visibility})
            else:
                hidden_n += 1
                hidden_pts += float(c.points)
        return {"id": ex.id, "number": ex.meta.number, "title": ex.meta.title, "section": ex.meta.section,
                "kind": "programming" if ex.id == "programming_exercise" else ex.meta.kind,
                "statement_html": render_statement(ex.statement()), "starter": ex.starter(),
                "functions": [{"name": f.name, "signature": f.signature, "doc": f.doc} for f in ex.functions],
                "checks": shown, "hidden": {"count": hidden_n, "points": hidden_pts}, "max_score": ex.max_score,
                "scenario": None, "assignment": assignment, "diagram_svg": _diagram(ex.folder),
                "variant": ex.variant_info() if values is not None else None,
                "playground_url": playground_link(ex)}
