"""The roster: the students of the course and their access codes (imported from a CSV)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import delete, select

from app.course.auth import RosterError, hash_code, new_access_code, parse_roster
from app.course.context import CourseContext, CourseError
from app.store.course_models import ApiTokenRow, SessionRow, StudentRow

__all__ = ["RosterService"]


def _student_dict(r: Any) -> dict[str, Any]:
    """A student (a :class:`StudentRow` or a roster entry: the same fields) as the endpoints show it."""
    return {"student_id": r.student_id, "name": r.name, "last_name": r.last_name, "first_name": r.first_name,
            "email": r.email}


class RosterService:
    """Import and list the students.

    Parameters
    ----------
    ctx
        The shared course state.
    """

    def __init__(self, ctx: CourseContext):
        self.ctx = ctx

    def import_roster(self, text: str, reset_codes: bool = False) -> dict[str, Any]:
        """Add or update the students of a roster CSV; new students (or all, with ``reset_codes``) get a code.

        The codes are returned once, here, and stored hashed. Hashing is slow on purpose (scrypt, ~50 ms a
        code): it is done before the write transaction, so the database's write lock is held for
        milliseconds, not seconds; the route runs this method in a thread (never on the event loop).
        """
        try:
            entries = parse_roster(text)
        except RosterError as exc:
            raise CourseError(422, ("body",), f"roster: {exc}") from None
        with self.ctx.db()() as s:
            known = set(s.scalars(select(StudentRow.student_id)))
        fresh: dict[str, tuple[str, str]] = {}  # student id -> (code, its hash)

        def code_for(student_id: str) -> tuple[str, str]:
            if student_id not in fresh:
                c = new_access_code()
                fresh[student_id] = (c, hash_code(c))
            return fresh[student_id]

        # the CPU work, outside any transaction: a code and its hash for each student who gets one (one
        # added or removed by another request meanwhile is hashed inside the transaction: rare)
        for e in entries:
            if reset_codes or e.student_id not in known:
                code_for(e.student_id)

        created = updated = 0
        out = []
        now = self.ctx.clock()
        with self.ctx.db().begin() as s:
            for e in entries:
                row = s.get(StudentRow, e.student_id)
                code = None
                if row is None:
                    code, digest = code_for(e.student_id)
                    s.add(StudentRow(student_id=e.student_id, name=e.name, last_name=e.last_name,
                                     first_name=e.first_name, email=e.email, code_hash=digest,
                                     created_at=now))
                    created += 1
                else:
                    row.name, row.last_name, row.first_name, row.email = e.name, e.last_name, e.first_name, e.email
                    if reset_codes:
                        code, digest = code_for(e.student_id)
                        row.code_hash = digest
                        # A new code ends what the old one opened: sessions and API tokens.
                        s.execute(delete(SessionRow).where(SessionRow.student_id == e.student_id))
                        s.execute(delete(ApiTokenRow).where(ApiTokenRow.student_id == e.student_id))
                    updated += 1
                item = _student_dict(e)
                if code is not None:
                    item["code"] = code
                    # a fragment: browsers never send it, so the code stays out of every access log
                    item["signin_link"] = f"/signin#student={e.student_id}&code={code}"
                out.append(item)
        return {"created": created, "updated": updated, "students": out}

    def list_students(self) -> list[dict[str, Any]]:
        """Every student (no codes), by id."""
        with self.ctx.db()() as s:
            rows = s.scalars(select(StudentRow).order_by(StudentRow.student_id)).all()
            return [_student_dict(r) for r in rows]
