"""Exercise and submission endpoints (issue 5's API), and ``install_course`` that wires the course API.

* ``GET /api/exercises``, ``GET /api/exercises/{id}``: anyone;
* ``POST /api/exercises/{id}/run``: anyone, visible checks only, not recorded;
* ``POST /api/exercises/{id}/submissions``: a signed-in student; graded and recorded;
* ``GET /api/gradings/{id}``: a queued or running grading's place, estimate and progress (``?wait=false`` of
  the two above answers at once with 202 and this state);
* ``GET /api/exercises/{id}/submissions``: the caller's own; ``GET /api/submissions/{id}``: owner or instructor.
"""

from __future__ import annotations

from typing import Any

import anyio
from fastapi import APIRouter, FastAPI, Path, Query, Request, Response
from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send

from app.api.auth_routes import router as auth_router
from app.api.course_schemas import COURSE_ERRORS, GRADING_ID_PATTERN, WAIT_QUERY, GradingState, SourceBody
from app.api.deps import (ClientAddress, CourseDep, CurrentPrincipal, CurrentStudent, OwnSubmissionsReader,
                          SubmissionReader, current_principal, instructor_principal)
from app.api.errors import ApiError
from app.api.instructor_routes import router as instructor_router
from app.course.context import CourseError
from app.course.service import CourseService
from app.settings import Settings

__all__ = ["router", "install_course", "install_course_errors"]

router = APIRouter(prefix="/api", tags=["exercises"], responses=COURSE_ERRORS)


@router.get("/exercises", summary="Examples and exercises, grouped by section")
def list_all(course: CourseDep, p: CurrentPrincipal) -> dict[str, Any]:
    """A signed-in student also gets their own status per exercise (attempts, best and last score)."""
    return course.catalog.listing(p)


@router.get("/exercises/{exercise_id}", summary="One exercise: statement, starter, visible checks")
def detail(exercise_id: str, course: CourseDep, p: CurrentPrincipal) -> dict[str, Any]:
    """The statement as HTML with MathML, the starter file, required functions, the visible checks by
    name, how many hidden checks there are and their points (never their parameters)."""
    return course.catalog.exercise_detail(exercise_id, p)


_QUEUED = {202: {"model": GradingState, "description": "`?wait=false`: queued; follow `status_url`"}}


@router.post("/exercises/{exercise_id}/run", summary="Run the visible checks (not recorded)", responses=_QUEUED)
async def run(exercise_id: str, body: SourceBody, response: Response, course: CourseDep, p: CurrentPrincipal,
              client: ClientAddress, wait: bool = Query(True, description=WAIT_QUERY)) -> dict[str, Any]:
    """Open to anyone: the student's code runs in the grader's sandbox; the report is the student view.

    Anonymous runs: one at a time per client address, a short time limit (LAB_ANONYMOUS_TIME_LIMIT_S) and
    a bounded share of the graders, after every signed-in grading in the queue."""
    out = await course.gradings.run(exercise_id, body.source, p, client=client, wait=wait)
    if not wait:
        response.status_code = 202
    return out


@router.post("/exercises/{exercise_id}/submissions", status_code=201, summary="Submit (signed-in student)",
             responses=_QUEUED)
async def submit(exercise_id: str, body: SourceBody, response: Response, course: CourseDep, p: CurrentStudent,
                 client: ClientAddress, wait: bool = Query(True, description=WAIT_QUERY)) -> dict[str, Any]:
    """Graded on every check and recorded; the response is the student view of the report. One grading
    (submission or run) at a time per student: another while one is queued or running gets 429."""
    out = await course.gradings.submit(exercise_id, body.source, p, client=client, wait=wait)
    if not wait:
        response.status_code = 202
    return out


@router.get("/gradings/{grading_id}", response_model=GradingState, summary="A queued or running grading's state")
def grading(course: CourseDep, p: CurrentPrincipal,
            grading_id: str = Path(pattern=GRADING_ID_PATTERN)) -> dict[str, Any]:
    """Position in the queue, estimated wait, progress while it runs; once done the answer run or submit
    would have given (`result`) or their error (`error`). Only the caller's own (404 otherwise)."""
    return course.gradings.grading(grading_id, p)


@router.get("/exercises/{exercise_id}/submissions", summary="My submissions of an exercise (newest first)")
def my_submissions(exercise_id: str, course: CourseDep, p: OwnSubmissionsReader) -> list[dict[str, Any]]:
    return course.submissions.own_submissions(exercise_id, p)


@router.get("/submissions/{submission_id}", summary="One submission (owner or instructor)")
def submission(submission_id: str, course: CourseDep, p: SubmissionReader) -> dict[str, Any]:
    return course.submissions.get_submission(submission_id, p)


class JobsGuard:
    """ASGI middleware: grading jobs live in the generic job tables, whose items hold students' files
    and full reports; ``/api/jobs/{id}...`` of a job that is not a sweep is answered only for the instructor.
    """

    def __init__(self, app: ASGIApp):
        self.app = app
        self._kinds: dict[str, str] = {}  # job id -> kind (a job's kind never changes): one look-up per job

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "") if scope["type"] == "http" else ""
        if path.startswith("/api/jobs/"):
            job_id = path[len("/api/jobs/"):].split("/", 1)[0]
            if self._kinds.get(job_id) != "sweep":
                request = Request(scope)
                # The database look-ups run in a worker thread, off the event loop.
                denied = await anyio.to_thread.run_sync(self._denied, request, job_id)
                if denied is not None:
                    await denied(scope, receive, send)
                    return
        await self.app(scope, receive, send)

    def _denied(self, request: Request, job_id: str) -> JSONResponse | None:
        svc: CourseService | None = getattr(request.app.state, "course", None)
        store = svc.store if svc is not None else None
        kind = self._kinds.get(job_id)
        if kind is None:
            job = store.get_job(job_id) if store is not None and job_id else None
            if job is None:
                return None  # the route answers 404
            kind = self._kinds[job_id] = job.kind
        if kind == "sweep":
            return None
        try:
            instructor_principal(current_principal(request))
        except CourseError as exc:
            return ApiError(exc.status, exc.errors, exc.type).response()
        return None


def install_course_errors(app: FastAPI) -> None:
    """Answer :class:`CourseError` in the app's error format ``{"message", "detail"}``."""

    @app.exception_handler(CourseError)
    async def course_error(request: Request, exc: CourseError) -> JSONResponse:
        resp = ApiError(exc.status, exc.errors, exc.type).response()
        for k, v in (exc.headers or {}).items():
            resp.headers[k] = v
        return resp


def install_course(app: FastAPI, settings: Settings) -> CourseService:
    """Add the course API to the app; the returned service is started in the lifespan (``start(store, executor)``)."""
    service = CourseService(settings)
    app.state.course = service
    install_course_errors(app)
    app.include_router(auth_router)
    app.include_router(router)
    app.include_router(instructor_router)
    app.add_middleware(JobsGuard)
    return service
