"""What every course resource shares: settings, database, clock, grading availability, errors, the caller.

:class:`CourseContext` is one object per server, made by :class:`app.course.service.CourseService` and
handed to every resource service (sign-in, roster, catalog, gradings, ...). They read its members at
call time, never copy them, so a test that swaps the clock or the settings swaps them for all at once.

:class:`CourseError` is how a resource answers the client (``app/api`` turns it into the API's
``{"message", "detail"}`` body); :class:`Principal` is the caller, decided by :mod:`app.course.sign_in`
and checked by the API's dependencies (``app/api/deps.py``) before a resource is asked.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Optional

from sqlalchemy.orm import sessionmaker

from app.settings import Settings

__all__ = ["CourseContext", "CourseError", "Principal", "ANONYMOUS", "Availability", "SubmissionHook", "not_found",
           "iso_utc"]

log = logging.getLogger("app.course")

#: ``() -> {"available", "level", "required", "reason"}``: may student code run here now?
Availability = Callable[[], dict[str, Any]]
#: ``(*, submission_id, student_id, exercise_id, score, max_score, timestamp) -> None``: told of every recorded
#: score (a new submission, or a regrade that changed one) after its transaction committed. The LTI tool's
#: score passback registers one (``app/lti``; the course package does not import it).
SubmissionHook = Callable[..., None]


class CourseError(Exception):
    """An error for the client: HTTP status, ``(loc, message)`` pairs and a type.

    Parameters
    ----------
    status
        HTTP status code.
    loc
        Where the error is (``("path", "exercise_id")``), or ``()`` for the request as a whole.
    message
        One sentence for the client.
    type_
        The machine-readable type in the body's ``detail`` (``not_found``, ``unauthorized``, ...).
    headers
        Extra response headers (``Retry-After``).
    """

    def __init__(self, status: int, loc: tuple[Any, ...], message: str, type_: str = "value_error",
                 headers: dict[str, str] | None = None):
        self.status, self.errors, self.type, self.headers = status, [(loc, message)], type_, headers
        super().__init__(message)


def not_found(loc: tuple[Any, ...], what: str) -> CourseError:
    """A 404 :class:`CourseError` of type ``not_found`` at ``loc``."""
    return CourseError(404, loc, what, "not_found")


@dataclass(frozen=True)
class Principal:
    """Who is calling: ``role`` anonymous | student | instructor, and how they authenticated."""

    role: str
    student_id: Optional[str] = None
    name: Optional[str] = None
    csrf_token: Optional[str] = None
    session_id: Optional[str] = None
    via: str = "none"  # "none" | "cookie" | "bearer"

    @property
    def is_instructor(self) -> bool:
        return self.role == "instructor"

    @property
    def is_student(self) -> bool:
        return self.role == "student"

    def public(self) -> dict[str, Any]:
        """What ``/api/auth/me`` shows of the caller."""
        return {"role": self.role, "student_id": self.student_id, "name": self.name, "csrf_token": self.csrf_token}


ANONYMOUS = Principal("anonymous")


def iso_utc(t: float) -> str:
    """POSIX time ``t`` as ISO 8601 in UTC with a ``Z`` (``2030-03-17T17:46:40Z``)."""
    return datetime.fromtimestamp(t, timezone.utc).isoformat().replace("+00:00", "Z")


class CourseContext:
    """The state every course resource needs.

    Parameters
    ----------
    settings
        Server settings (data dir, lifetimes, limits, backends).
    clock
        POSIX time source for deadlines, sessions and submission times (tests inject one).
    availability
        Whether student code may run here now (see :data:`Availability`); batches and gradings both ask.
    """

    def __init__(self, settings: Settings, clock: Callable[[], float], availability: Availability):
        self.settings = settings
        self.clock = clock
        self.availability = availability
        #: The started job store (its engine holds the course tables) and job executor; None until attached.
        self.store: Any = None
        self.executor: Any = None
        #: Sessions of the store's engine; None until attached.
        self.session: Optional[sessionmaker] = None
        #: Called by :meth:`submission_recorded` (see :data:`SubmissionHook`).
        self.on_submission_recorded: list[SubmissionHook] = []

    def attach(self, store: Any, executor: Any) -> None:
        """Use the started job store (same engine and tables) and the executor of batch and regrade jobs."""
        self.store, self.executor = store, executor
        self.session = sessionmaker(store.engine, expire_on_commit=False)

    def db(self) -> sessionmaker:
        """The session factory; 503 while the server is starting or stopping (no store attached)."""
        if self.session is None:
            raise CourseError(503, (), "the server is starting or stopping; try again", "unavailable")
        return self.session

    def data_dir(self) -> Path:
        """The server's data folder (the instructor credential is kept there)."""
        return self.settings.resolved_data_dir()

    def grading_status(self) -> dict[str, Any]:
        """The grader's availability (``available``, ``level``, ``required``, ``reason``) for /api/health."""
        return self.availability()

    def submission_recorded(self, *, submission_id: Optional[str], student_id: str, exercise_id: str, score: float,
                            max_score: float, timestamp: float) -> None:
        """Tell the :data:`SubmissionHook` s of a recorded score; a failing hook is logged, never the caller's
        error (the submission is recorded already)."""
        for hook in list(self.on_submission_recorded):
            try:
                hook(submission_id=submission_id, student_id=student_id, exercise_id=exercise_id, score=score,
                     max_score=max_score, timestamp=timestamp)
            except Exception:  # noqa: BLE001 - e.g. the LMS tables are unreachable: the grade stands
                log.exception("a submission hook failed for %s of %s", exercise_id, student_id)

    def require_grading(self) -> None:
        """503 with the reason when student code cannot be confined here (nothing is graded or counted)."""
        status = self.grading_status()
        if not status["available"]:
            raise CourseError(503, (), f"grading is unavailable: {status['reason']}", "grading_unavailable")
