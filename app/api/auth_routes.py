"""Sign-in, sessions and tokens (``/api/auth``); who is calling is decided in :mod:`app.api.deps`.

``POST /api/auth/login`` opens a session: the HTTP-only cookie ``lab_session`` (SameSite=Lax, Secure
over https) and the readable ``lab_csrf``, whose value cookie-authenticated state-changing requests
repeat in ``X-CSRF-Token``. ``POST /api/auth/token`` gives scripts a bearer token instead.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request, Response

from app.api.course_schemas import COURSE_ERRORS, LoginRequest, Me, TokenOut
from app.api.deps import CSRF_COOKIE, SESSION_COOKIE, ClientAddress, CourseDep, CurrentPrincipal, SignedInPrincipal
from app.course.context import ANONYMOUS, Principal
from app.course.service import CourseService

__all__ = ["router", "set_session_cookies"]

router = APIRouter(prefix="/api/auth", tags=["auth"], responses=COURSE_ERRORS)


def set_session_cookies(request: Request, response: Response, course: CourseService, p: Principal,
                        cookie: str, framed: bool = False) -> None:
    """Set the cookies of a new session on ``response``: ``lab_session`` (HTTP-only) and the readable ``lab_csrf``.

    Parameters
    ----------
    request
        The request that opened the session (Secure cookies over https).
    response
        Where the cookies go.
    course
        The course service (the session lifetime).
    p
        The session's principal (its CSRF token).
    cookie
        The session cookie's value.
    framed
        The session is opened inside another site's frame (an LTI launch from the LMS's page). Over https its
        cookies are then ``SameSite=None; Secure; Partitioned`` (CHIPS: kept for that LMS's frame only), else
        the browser would not send them from inside the frame; the CSRF header still guards every change.
        Over plain http browsers refuse ``SameSite=None``, so they stay Lax (open the tool in a new window).
    """
    secure = request.url.scheme == "https"
    cross_site = framed and secure
    same_site = "none" if cross_site else "lax"
    max_age = int(course.settings.session_lifetime_s)
    response.set_cookie(SESSION_COOKIE, cookie, max_age=max_age, httponly=True, samesite=same_site, secure=secure,
                        path="/")
    response.set_cookie(CSRF_COOKIE, p.csrf_token or "", max_age=max_age, httponly=False, samesite=same_site,
                        secure=secure, path="/")
    if cross_site:  # Starlette writes Partitioned only on Python >= 3.14 (http.cookies): add it to the two headers
        response.raw_headers[-2:] = [(k, v + b"; Partitioned" if k == b"set-cookie" else v)
                                     for k, v in response.raw_headers[-2:]]


@router.post("/login", response_model=Me, summary="Sign in (student code or instructor token)",
             responses={401: {"description": "bad credentials"}, 429: {"description": "too many failed attempts"}})
def login(body: LoginRequest, request: Request, response: Response, course: CourseDep,
          client: ClientAddress) -> dict[str, Any]:
    """Opens a session: sets the HTTP-only cookie `lab_session` and the readable `lab_csrf`."""
    p, cookie = course.sign_in.login(body.student_id, body.code, body.instructor_token, client)
    set_session_cookies(request, response, course, p, cookie)
    return p.public()


@router.post("/logout", response_model=Me, summary="Sign out")
def logout(response: Response, course: CourseDep, p: CurrentPrincipal) -> dict[str, Any]:
    course.sign_in.logout(p)
    response.delete_cookie(SESSION_COOKIE, path="/")
    response.delete_cookie(CSRF_COOKIE, path="/")
    return ANONYMOUS.public()


@router.get("/me", response_model=Me, summary="Who am I")
def me(p: CurrentPrincipal) -> dict[str, Any]:
    return p.public()


@router.post("/token", response_model=TokenOut, summary="An API token for scripts (signed-in users)")
def token(course: CourseDep, p: SignedInPrincipal) -> dict[str, Any]:
    """Send it as `Authorization: Bearer <token>`; such requests need no CSRF token."""
    return course.sign_in.create_api_token(p)
