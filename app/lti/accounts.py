"""Who an accepted launch signs in: the LMS user mapped to a student (made on their first launch) or given the
instructor's rights, the resource link and the launch recorded for score passback, and the session opened.

The session is the app's own (:class:`app.store.course_models.SessionRow`, the same cookie and CSRF token as
``POST /api/auth/login``, made with the same :func:`app.course.auth.new_token` / ``token_digest``), so every
page and endpoint treats a launched user like one who signed in with a code.

A student made by a launch has the id ``lti-`` + 12 hex digits of the SHA-256 of issuer and ``sub`` (the
same on every launch, so two first launches at once make one student) and no access code: they sign in only
through the LMS. Their name and email follow what the platform sends.
"""

from __future__ import annotations

import hashlib
import uuid
from typing import Any, Optional

from sqlalchemy import select

from app.course.context import CourseContext, Principal
from app.course.sign_in import open_session
from app.lti.claims import claim, is_instructor
from app.lti.launch import CheckedLaunch
from app.store.course_models import SessionRow, StudentRow
from app.store.lti_models import LtiContextRow, LtiLaunchRow, LtiUserRow

__all__ = ["lti_student_id", "person", "sign_in", "open_session", "record_context", "NO_CODE"]

#: The ``code_hash`` of a student made by a launch: no access code verifies against it.
NO_CODE = "lti"


def lti_student_id(issuer: str, sub: str) -> str:
    """The student id a launch gives the LMS user ``(issuer, sub)``."""
    return "lti-" + hashlib.sha256(f"{issuer}\n{sub}".encode()).hexdigest()[:12]


def person(payload: dict[str, Any]) -> dict[str, str]:
    """``name``, ``first_name``, ``last_name``, ``email`` from the id_token's identity claims (empty if absent)."""
    first = str(payload.get("given_name") or "")[:200]
    last = str(payload.get("family_name") or "")[:200]
    name = str(payload.get("name") or " ".join(p for p in (first, last) if p))[:200]
    return {"name": name, "first_name": first, "last_name": last, "email": str(payload.get("email") or "")[:320]}


def _user(s: Any, launch: CheckedLaunch, now: float) -> tuple[str, Optional[str], str]:
    """``(role, student id or None, display name)`` of the launch's user, making the student if needed."""
    iss, sub = launch.platform.issuer, str(launch.payload["sub"])[:255]
    who = person(launch.payload)
    instructor = is_instructor(claim(launch.payload, "roles", []) or [])
    row = s.get(LtiUserRow, (iss, sub))
    if row is None:
        row = LtiUserRow(issuer=iss, sub=sub, student_id=None, role="instructor" if instructor else "student",
                         name=who["name"], email=who["email"], created_at=now, last_launch_at=now)
        s.add(row)
    row.last_launch_at = now
    row.name, row.email = who["name"] or row.name, who["email"] or row.email
    if instructor:
        row.role = "instructor"
        return "instructor", None, row.name or "instructor"
    row.role = "student"
    sid = row.student_id or lti_student_id(iss, sub)
    student = s.get(StudentRow, sid)
    if student is None:
        student = StudentRow(student_id=sid, name=who["name"], last_name=who["last_name"],
                             first_name=who["first_name"], email=who["email"], code_hash=NO_CODE, created_at=now)
        s.add(student)
    else:
        for field in ("name", "last_name", "first_name", "email"):
            if who[field]:
                setattr(student, field, who[field])
    row.student_id = sid
    return "student", sid, student.name


def record_context(s: Any, launch: CheckedLaunch, target: tuple[Optional[str], Optional[str]], now: float
                   ) -> Optional[LtiContextRow]:
    """Create or update the resource link of a resource-link launch (what it opens, its line item and scopes);
    None for a launch without a resource link."""
    link = claim(launch.payload, "resource_link") or {}
    link_id = str(link.get("id") or "")[:255] if isinstance(link, dict) else ""
    if not link_id:
        return None
    ags = claim(launch.payload, "ags_endpoint") or {}
    ags = ags if isinstance(ags, dict) else {}
    context = claim(launch.payload, "context") or {}
    context = context if isinstance(context, dict) else {}
    p = launch.platform
    row = s.scalars(select(LtiContextRow).where(LtiContextRow.platform_id == p.id,
                                                LtiContextRow.deployment_id == p.deployment_id,
                                                LtiContextRow.resource_link_id == link_id)).first()
    if row is None:
        row = LtiContextRow(id=uuid.uuid4().hex, platform_id=p.id, deployment_id=p.deployment_id,
                            resource_link_id=link_id, scopes=[], updated_at=now)
        s.add(row)
    row.context_id = str(context["id"])[:255] if context.get("id") else None
    row.context_title = str(context["title"])[:255] if context.get("title") else None
    row.target_kind, row.target_id = target
    row.lineitem_url = ags.get("lineitem") if isinstance(ags.get("lineitem"), str) else None
    row.lineitems_url = ags.get("lineitems") if isinstance(ags.get("lineitems"), str) else None
    row.scopes = [x for x in ags.get("scope", []) if isinstance(x, str)] if isinstance(ags.get("scope"), list) else []
    row.updated_at = now
    return row


def sign_in(ctx: CourseContext, launch: CheckedLaunch, target: tuple[Optional[str], Optional[str]]
            ) -> tuple[Principal, str, Optional[LtiContextRow]]:
    """Map the launch's user, record the resource link (and, for a student, that they launched it) and open a
    session, in one transaction: ``(principal, session cookie value, resource link or None)``."""
    now = ctx.clock()
    with ctx.db().begin() as s:
        role, sid, name = _user(s, launch, now)
        row = record_context(s, launch, target, now)
        s.flush()
        if row is not None and sid is not None:
            seen = s.get(LtiLaunchRow, (row.id, sid))
            if seen is None:
                s.add(LtiLaunchRow(context_pk=row.id, student_id=sid, sub=str(launch.payload["sub"])[:255],
                                   last_launch_at=now))
            else:
                seen.last_launch_at = now
        principal, cookie = open_session(s, ctx, role, sid, name)
    return principal, cookie, row
