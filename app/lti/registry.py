"""The platform registry: the LMS registrations the instructor entered (``/api/instructor/lti/platforms``).

A registration is an issuer, the client id the platform gave the tool and one deployment id, with the
platform's three endpoints. An LMS with several deployments of the tool is registered once per deployment.
"""

from __future__ import annotations

import uuid
from typing import Any, Optional

from sqlalchemy import delete, select
from sqlalchemy.exc import IntegrityError

from app.course.context import CourseContext, CourseError, iso_utc, not_found
from app.store.lti_models import LtiPlatformRow

__all__ = ["PlatformRegistry", "platform_dict", "PLATFORM_FIELDS"]

#: What a registration holds besides its id and creation time, in the order the API shows them.
PLATFORM_FIELDS = ("issuer", "client_id", "deployment_id", "auth_login_url", "auth_token_url", "key_set_url")


def platform_dict(row: LtiPlatformRow) -> dict[str, Any]:
    """A registration as the API shows it."""
    return {"id": row.id, **{f: getattr(row, f) for f in PLATFORM_FIELDS}, "created_at": iso_utc(row.created_at)}


class PlatformRegistry:
    """Add, list, find and remove platform registrations.

    Parameters
    ----------
    ctx
        The course's shared state (database, clock).
    """

    def __init__(self, ctx: CourseContext):
        self.ctx = ctx

    def add(self, values: dict[str, str]) -> dict[str, Any]:
        """Register a platform (``values`` has every :data:`PLATFORM_FIELDS`, validated by the API's model).

        Raises
        ------
        CourseError
            409 when the same issuer, client id and deployment id are registered already.
        """
        row = LtiPlatformRow(id=uuid.uuid4().hex, created_at=self.ctx.clock(), **{f: values[f] for f in PLATFORM_FIELDS})
        try:
            with self.ctx.db().begin() as s:
                s.add(row)
        except IntegrityError:
            raise CourseError(409, ("body", "deployment_id"),
                              "this issuer, client_id and deployment_id are registered already", "conflict") from None
        return platform_dict(row)

    def list(self) -> list[dict[str, Any]]:
        """Every registration, oldest first."""
        with self.ctx.db()() as s:
            rows = s.scalars(select(LtiPlatformRow).order_by(LtiPlatformRow.created_at, LtiPlatformRow.id)).all()
            return [platform_dict(r) for r in rows]

    def remove(self, platform_id: str) -> LtiPlatformRow:
        """Remove a registration, with its login states, launch contexts and queued scores (404 if unknown).
        The students made by its launches stay, with their submissions."""
        with self.ctx.db().begin() as s:
            row = s.get(LtiPlatformRow, platform_id)
            if row is None:
                raise not_found(("path", "platform_id"), f"no LTI platform {platform_id!r}")
            s.execute(delete(LtiPlatformRow).where(LtiPlatformRow.id == platform_id))
        return row

    def by_issuer(self, issuer: str, client_id: Optional[str] = None) -> list[LtiPlatformRow]:
        """The registrations of ``issuer`` (and of ``client_id``, when given)."""
        q = select(LtiPlatformRow).where(LtiPlatformRow.issuer == issuer)
        if client_id is not None:
            q = q.where(LtiPlatformRow.client_id == client_id)
        with self.ctx.db()() as s:
            return list(s.scalars(q.order_by(LtiPlatformRow.created_at, LtiPlatformRow.id)))
