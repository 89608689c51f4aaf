"""FastAPI dependencies of the course endpoints: the course service, the client's address, who is calling.

An endpoint says what it needs in its signature, and the check runs before the endpoint does::

    def roster(course: CourseDep) -> ...                       # the service
    def submit(..., p: CurrentStudent) -> ...                   # 401 anonymous, 403 not a student
    router = APIRouter(dependencies=[Depends(instructor_principal)])   # 401 anonymous, 403 a student

Who is calling is decided on the server for every request: a bearer token (scripts; no CSRF token
needed, browsers never add one on their own) or the ``lab_session`` cookie (HTTP-only, SameSite=Lax,
Secure over https). A state-changing request (POST, PUT, PATCH, DELETE) authenticated by the cookie
must repeat the session's CSRF token in ``X-CSRF-Token`` (the value is also in the readable cookie
``lab_csrf`` and in the sign-in response), else 403. Refusals are :class:`CourseError`, answered as
the API's ``{"message", "detail"}`` body.
"""

from __future__ import annotations

import hmac
from typing import Annotated, Callable

from fastapi import Depends, Request

from app.course.context import CourseError, Principal
from app.course.service import CourseService

__all__ = ["course_service", "CourseDep", "client_address", "ClientAddress", "current_principal",
           "CurrentPrincipal", "signed_in", "SignedInPrincipal", "SubmissionReader", "OwnSubmissionsReader",
           "current_student", "CurrentStudent", "instructor_principal", "InstructorPrincipal", "SESSION_COOKIE",
           "CSRF_COOKIE"]

SESSION_COOKIE = "lab_session"
CSRF_COOKIE = "lab_csrf"
_UNSAFE = {"POST", "PUT", "PATCH", "DELETE"}


def course_service(request: Request) -> CourseService:
    """The app's course service (made by ``install_course``)."""
    return request.app.state.course


CourseDep = Annotated[CourseService, Depends(course_service)]


def client_address(request: Request) -> str:
    """The caller's address, as the sign-in limits and the anonymous grading limits key on it."""
    return request.client.host if request.client is not None else "unknown"


ClientAddress = Annotated[str, Depends(client_address)]


def current_principal(request: Request) -> Principal:
    """The caller (anonymous too), with the CSRF check for cookie-authenticated state-changing requests.

    A bearer token that is not valid is a 401, not anonymity (:meth:`app.course.sign_in.SignInService.resolve`).
    """
    p = course_service(request).sign_in.resolve(request.cookies.get(SESSION_COOKIE),
                                                request.headers.get("authorization"))
    if request.method in _UNSAFE and p.via == "cookie":
        sent = request.headers.get("x-csrf-token") or ""
        if not sent or not hmac.compare_digest(sent.encode(), (p.csrf_token or "").encode()):
            raise CourseError(403, ("header", "X-CSRF-Token"),
                              "missing or wrong CSRF token: send the session's csrf_token (cookie lab_csrf) in the "
                              "X-CSRF-Token header", "forbidden")
    return p


CurrentPrincipal = Annotated[Principal, Depends(current_principal)]


def signed_in(message: str) -> Callable[[Principal], Principal]:
    """A dependency admitting any signed-in caller; anonymous ones get 401 with ``message``.

    Parameters
    ----------
    message
        What the 401 says (each endpoint says what signing in is for).
    """

    def dependency(p: CurrentPrincipal) -> Principal:
        if p.role == "anonymous":
            raise CourseError(401, (), message, "unauthorized")
        return p

    return dependency


#: A signed-in caller of any role (``POST /api/auth/token``).
SignedInPrincipal = Annotated[Principal, Depends(signed_in("sign in first"))]
#: A signed-in caller reading one submission (its owner, or the instructor: the service answers others 404).
SubmissionReader = Annotated[Principal, Depends(signed_in("sign in to see submissions"))]
#: A signed-in caller listing their own submissions of an exercise.
OwnSubmissionsReader = Annotated[Principal, Depends(signed_in("sign in to see your submissions"))]


def current_student(p: CurrentPrincipal) -> Principal:
    """A signed-in student (only students submit): 401 anonymous, 403 the instructor."""
    if p.role == "anonymous":
        raise CourseError(401, (), "sign in to submit; anonymous runs are not recorded (use .../run)",
                          "unauthorized")
    if not p.is_student:
        raise CourseError(403, (), "only students submit; the instructor can use .../run", "forbidden")
    return p


CurrentStudent = Annotated[Principal, Depends(current_student)]


def instructor_principal(p: CurrentPrincipal) -> Principal:
    """The instructor: 401 anonymous, 403 a student."""
    if p.role == "anonymous":
        raise CourseError(401, (), "sign in as the instructor", "unauthorized")
    if not p.is_instructor:
        raise CourseError(403, (), "this endpoint is for the instructor", "forbidden")
    return p


InstructorPrincipal = Annotated[Principal, Depends(instructor_principal)]
