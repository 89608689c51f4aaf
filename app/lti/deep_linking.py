"""Deep Linking 2.0: an instructor launching from the LMS's "add content" picks exercises or assignments; the
tool answers with a signed ``LtiDeepLinkingResponse`` that the browser posts to the platform.

Each choice becomes an ``ltiResourceLink`` content item whose ``url`` is the exercise's page (or, for an
assignment, the tool's home page), with ``custom`` naming it (``{"exercise": id}`` or ``{"assignment": id}``,
which the launch reads back) and a ``lineItem`` with ``scoreMaximum`` (the exercise's points, or the sum of
the assignment's), so the platform makes a gradebook column for it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import jwt
from sqlalchemy import select

from app.course.auth import new_token
from app.course.context import CourseContext
from app.grading import list_exercises, load_exercise
from app.lti.claims import CLAIM, DEEP_LINKING_RESPONSE, LTI_VERSION
from app.lti.keys import ALGORITHM, ToolKeys
from app.store.course_models import AssignmentRow
from app.store.lti_models import LtiPlatformRow

__all__ = ["Choice", "choices", "response_jwt", "content_item", "RESPONSE_LIFETIME_S"]

#: Lifetime of the response JWT [s]: the browser posts it at once.
RESPONSE_LIFETIME_S = 300


@dataclass(frozen=True)
class Choice:
    """Something the instructor can place in the course: ``kind`` exercise | assignment."""

    kind: str
    id: str
    title: str
    score_maximum: float
    exercises: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        """The form value of this choice (``exercise:<id>`` or ``assignment:<id>``)."""
        return f"{self.kind}:{self.id}"


def choices(ctx: CourseContext) -> list[Choice]:
    """Every gradable exercise (by id), then every assignment (oldest first)."""
    out: list[Choice] = []
    max_of: dict[str, float] = {}
    for eid in list_exercises():
        ex = load_exercise(eid)
        max_of[eid] = ex.max_score
        number = f"Exercise {ex.meta.number}: " if ex.meta.number else ""
        out.append(Choice("exercise", eid, f"{number}{ex.meta.title}", ex.max_score))
    with ctx.db()() as s:
        for a in s.scalars(select(AssignmentRow).order_by(AssignmentRow.created_at, AssignmentRow.id)):
            exs = tuple(a.exercises or ())
            out.append(Choice("assignment", a.id, a.title, sum(max_of.get(e, 0.0) for e in exs), exs))
    return out


def content_item(choice: Choice, base_url: str) -> dict[str, Any]:
    """The ``ltiResourceLink`` content item of one choice (``base_url`` ends with ``/``)."""
    url = f"{base_url}exercises/{choice.id}" if choice.kind == "exercise" else base_url
    return {"type": "ltiResourceLink", "title": choice.title, "url": url, "custom": {choice.kind: choice.id},
            "lineItem": {"scoreMaximum": choice.score_maximum, "label": choice.title, "resourceId": choice.key,
                         "tag": "nonlinear-control-lab"}}


def response_jwt(keys: ToolKeys, platform: LtiPlatformRow, deployment_id: str, items: Sequence[dict[str, Any]],
                 data: Optional[Any] = None, message: Optional[str] = None, now: Optional[float] = None) -> str:
    """The signed ``LtiDeepLinkingResponse``: issuer the tool's client id, audience the platform's issuer.

    Parameters
    ----------
    keys
        The tool's key pair (the JWT's ``kid`` names the current key).
    platform
        The registration the request came from.
    deployment_id
        The request's deployment.
    items
        The content items (:func:`content_item`).
    data
        The request's ``data``, returned unchanged (left out when None).
    message
        A line for the platform to show the instructor.
    now
        POSIX time of ``iat`` (default: now).
    """
    kid, private = keys.signing_key()
    t = int(time.time() if now is None else now)
    payload: dict[str, Any] = {
        "iss": platform.client_id, "aud": platform.issuer, "azp": platform.client_id, "iat": t,
        "exp": t + RESPONSE_LIFETIME_S, "nonce": new_token(),
        CLAIM["deployment_id"]: deployment_id, CLAIM["message_type"]: DEEP_LINKING_RESPONSE,
        CLAIM["version"]: LTI_VERSION, CLAIM["content_items"]: list(items)}
    if data is not None:
        payload[CLAIM["data"]] = data
    if message:
        payload[CLAIM["msg"]] = message
    return jwt.encode(payload, private, algorithm=ALGORITHM, headers={"kid": kid})
