"""Instructor endpoints: roster, assignments, gradebook, full reports, exports, batches, similarity.

Every route depends on :func:`app.api.deps.instructor_principal`: anonymous callers get 401, students 403.
"""

from __future__ import annotations

from typing import Any, Literal, Optional

from fastapi import APIRouter, Depends, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import PlainTextResponse

from app.api.course_schemas import (COURSE_ERRORS, AssignmentIn, AssignmentPatch, BatchStatus, RetryIn, RetryOut,
                                    assignment_columns)
from app.api.deps import CourseDep, InstructorPrincipal, instructor_principal
from app.api.uploads import uploaded
from app.course.context import CourseError

__all__ = ["router"]

router = APIRouter(prefix="/api/instructor", tags=["instructor"], dependencies=[Depends(instructor_principal)],
                   responses=COURSE_ERRORS)


@router.get("/roster", summary="The students")
def roster(course: CourseDep) -> list[dict[str, Any]]:
    return course.roster.list_students()


@router.post("/roster", summary="Import a roster CSV (text body or multipart file); returns new access codes once")
async def import_roster(request: Request, course: CourseDep,
                        reset_codes: bool = Query(False, description="new codes for everyone")) -> dict[str, Any]:
    """Columns: student_id, email and name (or last_name + first_name). Students already on the roster are
    updated and keep their code unless `reset_codes`."""
    data, _ = await uploaded(request)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise CourseError(422, ("body",), "the roster must be UTF-8 text (CSV)") from None
    # scrypt for every new code (~1.7 s for 30 students): in a thread, so other requests are answered meanwhile
    return await run_in_threadpool(course.roster.import_roster, text, reset_codes)


@router.get("/gradebook", summary="Gradebook as JSON")
def gradebook(course: CourseDep) -> dict[str, Any]:
    return course.gradebook.table()


@router.get("/gradebook.csv", summary="Gradebook as CSV",
            responses={200: {"content": {"text/csv": {"schema": {"type": "string"}}}, "description": "the CSV file"}})
def gradebook_csv(course: CourseDep, assignment: Optional[str] = Query(
        None, description="one assignment: exactly student_id, last_name, first_name, email, raw_score, "
                          "late_submission_penalty, score, max_score")) -> PlainTextResponse:
    text = course.gradebook.csv(assignment)
    name = f"gradebook-{assignment}.csv" if assignment else "gradebook.csv"
    return PlainTextResponse(text, media_type="text/csv",
                             headers={"Content-Disposition": f'attachment; filename="{name}"'})


@router.get("/students/{student_id}/submissions", summary="A student's submissions with full reports")
def student_submissions(student_id: str, course: CourseDep) -> list[dict[str, Any]]:
    return course.submissions.student_submissions(student_id)


@router.get("/submissions/{submission_id}", summary="One submission with its full report")
def submission(submission_id: str, course: CourseDep, p: InstructorPrincipal) -> dict[str, Any]:
    return course.submissions.get_submission(submission_id, p)


@router.get("/submissions/{submission_id}/export", summary="Gradescope or PrairieLearn results of a submission")
def export(submission_id: str, course: CourseDep,
           format: Literal["gradescope", "prairielearn"] = Query("gradescope")) -> dict[str, Any]:
    return course.submissions.export_submission(submission_id, format)


@router.get("/assignments", summary="Assignments")
def assignments(course: CourseDep) -> list[dict[str, Any]]:
    return course.assignments.list_assignments()


@router.post("/assignments", status_code=201, summary="Create an assignment")
def create_assignment(body: AssignmentIn, course: CourseDep) -> dict[str, Any]:
    return course.assignments.create_assignment(assignment_columns(body, partial=False))


@router.patch("/assignments/{assignment_id}", summary="Change an assignment")
def update_assignment(assignment_id: str, body: AssignmentPatch, course: CourseDep) -> dict[str, Any]:
    return course.assignments.update_assignment(assignment_id, assignment_columns(body, partial=True))


@router.delete("/assignments/{assignment_id}", status_code=204, summary="Delete an assignment")
def delete_assignment(assignment_id: str, course: CourseDep) -> None:
    course.assignments.delete_assignment(assignment_id)


@router.post("/batches", status_code=202, summary="Grade a zip of a whole class's submissions")
async def create_batch(request: Request, course: CourseDep, exercise: Optional[str] = Query(
        None, description="the exercise every file is for (else named in each path)")) -> dict[str, Any]:
    """A zip (multipart field `file`, or the raw body) named as documented in the README."""
    data, fields = await uploaded(request)
    return course.batches.create_batch(data, exercise or fields.get("exercise") or None)


# exclude_unset: `recorded` and `results` appear only once the job has ended, as before the model
@router.get("/batches/{job_id}", response_model=BatchStatus, response_model_exclude_unset=True,
            summary="Progress of a batch or regrade; results when finished")
def batch_status(job_id: str, course: CourseDep) -> dict[str, Any]:
    """Counts and timing; `stalled` lists the running items whose lease has expired (their worker is gone)
    or that have run longer than LAB_STALL_S, with the worker holding each."""
    return course.batches.batch_status(job_id)


@router.delete("/batches/{job_id}", response_model=BatchStatus, response_model_exclude_unset=True,
               summary="Cancel a batch or regrade")
def cancel_batch(job_id: str, course: CourseDep) -> dict[str, Any]:
    return course.batches.cancel_batch(job_id)


@router.post("/jobs/{job_id}/retry", status_code=202, response_model=RetryOut,
             summary="Grade the failed items of a batch or regrade again")
def retry_job(job_id: str, course: CourseDep, body: Optional[RetryIn] = None) -> dict[str, Any]:
    """Puts the failed items (all, or `items`) back to pending and queues them; graded items are kept.
    404 unknown job, 409 nothing failed (or the job was cancelled)."""
    return course.batches.retry_batch(job_id, body.items if body is not None else None)


@router.post("/exercises/{exercise_id}/regrade", status_code=202, summary="Regrade every submission of an exercise")
def regrade(exercise_id: str, course: CourseDep) -> dict[str, Any]:
    return course.batches.regrade(exercise_id)


@router.get("/similarity", summary="Near-identical submissions of an exercise (a hint, not a verdict)")
def similarity(course: CourseDep, exercise: str = Query(...),
               threshold: float = Query(0.9, gt=0.0, le=1.0)) -> dict[str, Any]:
    return course.submissions.similarity(exercise, threshold)
