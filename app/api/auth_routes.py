"""Sign-in, sessions and tokens; the ``principal`` dependency every course endpoint uses.

Who is calling is decided here, on the server, for every request: a bearer
token (scripts; no CSRF token needed, browsers never add one on their own)
or the ``lab_session`` cookie (HTTP-only, SameSite=Lax, Secure over https).
A state-changing request (POST, PUT, PATCH, DELETE) authenticated by the
cookie must repeat the session's CSRF token in ``X-CSRF-Token`` (the value is
also in the readable cookie ``lab_csrf`` and in the sign-in response), else 403.
"""

from __future__ import annotations

import hmac
from typing import Any

from fastapi import APIRouter, Depends, FastAPI, Request, Response
from fastapi.responses import JSONResponse

from app.api.course_schemas import COURSE_ERRORS, LoginRequest, Me, TokenOut
from app.api.errors import ApiError
from app.course.service import CourseError, CourseService, Principal

__all__ = ["router", "principal", "course_service", "install_course_errors", "SESSION_COOKIE", "CSRF_COOKIE"]

SESSION_COOKIE = "lab_session"
CSRF_COOKIE = "lab_csrf"
_UNSAFE = {"POST", "PUT", "PATCH", "DELETE"}

router = APIRouter(prefix="/api/auth", tags=["auth"], responses=COURSE_ERRORS)


def course_service(request: Request) -> CourseService:
    return request.app.state.course


def principal(request: Request) -> Principal:
    """The caller, with the CSRF check for cookie-authenticated state-changing requests."""
    p = course_service(request).resolve(request.cookies.get(SESSION_COOKIE), request.headers.get("authorization"))
    if request.method in _UNSAFE and p.via == "cookie":
        sent = request.headers.get("x-csrf-token") or ""
        if not sent or not hmac.compare_digest(sent.encode(), (p.csrf_token or "").encode()):
            raise CourseError(403, ("header", "X-CSRF-Token"),
                              "missing or wrong CSRF token: send the session's csrf_token (cookie lab_csrf) in the "
                              "X-CSRF-Token header", "forbidden")
    return p


def install_course_errors(app: FastAPI) -> None:
    """Answer :class:`CourseError` in the app's error format ``{"message", "detail"}``."""

    @app.exception_handler(CourseError)
    async def course_error(request: Request, exc: CourseError) -> JSONResponse:
        resp = ApiError(exc.status, exc.errors, exc.type).response()
        for k, v in (exc.headers or {}).items():
            resp.headers[k] = v
        return resp


def _client(request: Request) -> str:
    return request.client.host if request.client is not None else "unknown"


@router.post("/login", response_model=Me, summary="Sign in (student code or instructor token)",
             responses={401: {"description": "bad credentials"}, 429: {"description": "too many failed attempts"}})
def login(body: LoginRequest, request: Request, response: Response) -> dict[str, Any]:
    """Opens a session: sets the HTTP-only cookie `lab_session` and the readable `lab_csrf`."""
    svc = course_service(request)
    p, cookie = svc.login(body.student_id, body.code, body.instructor_token, _client(request))
    secure = request.url.scheme == "https"
    max_age = int(svc.settings.session_lifetime_s)
    response.set_cookie(SESSION_COOKIE, cookie, max_age=max_age, httponly=True, samesite="lax", secure=secure,
                        path="/")
    response.set_cookie(CSRF_COOKIE, p.csrf_token or "", max_age=max_age, httponly=False, samesite="lax",
                        secure=secure, path="/")
    return p.public()


@router.post("/logout", response_model=Me, summary="Sign out")
def logout(request: Request, response: Response, p: Principal = Depends(principal)) -> dict[str, Any]:
    course_service(request).logout(p)
    response.delete_cookie(SESSION_COOKIE, path="/")
    response.delete_cookie(CSRF_COOKIE, path="/")
    return Principal("anonymous").public()


@router.get("/me", response_model=Me, summary="Who am I")
def me(p: Principal = Depends(principal)) -> dict[str, Any]:
    return p.public()


@router.post("/token", response_model=TokenOut, summary="An API token for scripts (signed-in users)")
def token(request: Request, p: Principal = Depends(principal)) -> dict[str, Any]:
    """Send it as `Authorization: Bearer <token>`; such requests need no CSRF token."""
    return course_service(request).create_api_token(p)
