"""Pydantic models of the course endpoints (sign-in, exercises, submissions, assignments)."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Any, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, StrictBool, field_validator, model_validator

from app.api.schemas import ErrorResponse
from app.grading.grade import MAX_SOURCE_BYTES

__all__ = ["COURSE_ERRORS", "LoginRequest", "Me", "SourceBody", "LatePolicy", "AssignmentIn", "AssignmentPatch", "TokenOut",
           "assignment_columns", "GradingState", "GradingProgress", "GradingError", "GRADING_ID_PATTERN", "WAIT_QUERY",
           "StalledItem", "BatchStatus"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class LoginRequest(_Strict):
    """Either a student's id and access code, or the instructor's token."""

    student_id: Optional[str] = Field(None, min_length=1, max_length=64, examples=["s001"])
    code: Optional[str] = Field(None, min_length=1, max_length=200)
    instructor_token: Optional[str] = Field(None, min_length=1, max_length=500)

    @model_validator(mode="after")
    def _one_form(self) -> "LoginRequest":
        student = self.student_id is not None or self.code is not None
        if self.instructor_token is not None and student:
            raise ValueError("give either student_id and code, or instructor_token, not both")
        if self.instructor_token is None and (self.student_id is None or self.code is None):
            raise ValueError("give student_id and code (a student), or instructor_token (the instructor)")
        return self


class Me(BaseModel):
    role: Literal["anonymous", "student", "instructor"]
    student_id: Optional[str] = None
    name: Optional[str] = None
    csrf_token: Optional[str] = None


class TokenOut(BaseModel):
    token: str
    expires_at: str


class SourceBody(_Strict):
    """The student's Python file as text."""

    source: str = Field(max_length=MAX_SOURCE_BYTES, description="the whole submission file")


#: A grading's id: 32 lowercase hex digits (128 random bits).
GRADING_ID_PATTERN = r"^[0-9a-f]{32}$"

#: What ``?wait=`` of run and submit means (the description of the query parameter).
WAIT_QUERY = ("true (the default): answer when the grading is done, with the report (and `grading`: position, "
              "wait, time limit); false: answer at once with 202 and the grading's state (GradingState), then "
              "follow its `status_url`")


class GradingProgress(BaseModel):
    """Checks finished so far, of how many, and the check running now (hidden checks by number only)."""

    done: int
    total: int
    current: Optional[str] = None


class GradingError(BaseModel):
    """Why a grading failed: the HTTP status the synchronous call would have answered, and its error body."""

    status: int
    message: str
    detail: list[dict[str, Any]] = []


class GradingState(BaseModel):
    """A queued, running or ended grading (``?wait=false`` of run and submit; ``GET /api/gradings/{id}``)."""

    id: str = Field(description="the grading's id (unguessable; kept for a while after it ends)")
    kind: Literal["run", "submission"]
    exercise_id: str
    state: Literal["queued", "running", "done", "failed"]
    position: Optional[int] = Field(None, description="1: the next to start (queued only)")
    queue_length: int = Field(description="gradings waiting now, all kinds")
    estimated_wait_s: Optional[float] = Field(None, description="until it starts, from recent grading times [s]")
    estimated_left_s: Optional[float] = Field(None, description="until it ends, from recent grading times [s]")
    elapsed_s: float = Field(description="since it was queued [s]")
    time_limit_s: float = Field(description="the grading's time budget [s] (shorter for anonymous runs)")
    checks: int = Field(description="how many checks it runs")
    progress: Optional[GradingProgress] = Field(None, description="reported by the grader while it runs, if it "
                                                                  "reports progress (the default grader does not)")
    note: Optional[str] = Field(None, description="e.g. why the time limit is shorter")
    status_url: str
    result: Optional[dict[str, Any]] = Field(None, description="state done: the synchronous answer (the run's "
                                                               "report, or the recorded submission)")
    error: Optional[GradingError] = None


class LatePolicy(_Strict):
    per_day: float = Field(0.0, ge=0.0, le=1.0, description="share of the maximum score lost per day late")
    max_days: Optional[int] = Field(None, ge=0, le=365, description="days counted at most (null: no cap)")


def _utc(v: datetime) -> float:
    # A due date without a time zone is read as UTC.
    return (v if v.tzinfo is not None else v.replace(tzinfo=timezone.utc)).timestamp()


class AssignmentIn(_Strict):
    id: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$", examples=["hw1"])
    title: str = Field(min_length=1, max_length=200)
    exercises: list[str] = Field(min_length=1, max_length=100)
    due_at: datetime = Field(description="ISO 8601; without a time zone: UTC")
    late_policy: LatePolicy = Field(default_factory=LatePolicy)
    submission_limit: Optional[int] = Field(None, ge=1, le=10_000, description="per student per exercise")
    counts: Literal["best", "last"] = "best"
    variants: StrictBool = Field(False, description="every student gets their own numbers for the exercises that "
                                              "declare variants (issue 15); false: the book's numbers for all")

    @field_validator("exercises")
    @classmethod
    def _unique(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v):
            raise ValueError("exercises must not repeat")
        return v


class AssignmentPatch(_Strict):
    title: Optional[str] = Field(None, min_length=1, max_length=200)
    exercises: Optional[list[str]] = Field(None, min_length=1, max_length=100)
    due_at: Optional[datetime] = None
    late_policy: Optional[LatePolicy] = None
    submission_limit: Optional[int] = Field(None, ge=1, le=10_000)
    counts: Optional[Literal["best", "last"]] = None
    variants: Optional[StrictBool] = Field(None, description="per-student numbers on or off (submissions keep the "
                                                       "numbers they were graded with)")


def assignment_columns(body: BaseModel, partial: bool) -> dict[str, Any]:
    """The table columns of an assignment body (``partial``: only the fields that were sent)."""
    data = body.model_dump(exclude_unset=partial)
    out: dict[str, Any] = {}
    for k, v in data.items():
        if v is None and k != "submission_limit":
            continue  # null only clears the submission limit; other fields keep their value
        if k == "due_at":
            out["due_at"] = _utc(v)
        elif k == "late_policy":
            lp = v or {}
            out["late_per_day"] = float(lp.get("per_day", 0.0))
            out["late_max_days"] = lp.get("max_days")
        else:
            out[k] = v
    return out


def _err(description: str) -> dict:
    return {"model": ErrorResponse, "description": description}


#: The error answers every course endpoint may give (documented in the OpenAPI schema).
COURSE_ERRORS: dict = {
    401: _err("not signed in, or bad credentials"),
    403: _err("signed in, but not allowed (wrong role or missing/wrong X-CSRF-Token)"),
    404: _err("no such exercise, submission, student, assignment or job (or not yours)"),
    409: _err("conflict, e.g. the submission limit is reached"),
    413: _err("request body over the server's size limit"),
    422: _err("invalid request; the message names the field"),
    429: _err("too many failed sign-in attempts, or a grading limit (one grading in flight per student or per "
              "anonymous client address; the anonymous share of the graders is full); see Retry-After"),
    503: _err("the grading backend is unavailable, or the grading queue is full (see Retry-After)"),
}


class RetryIn(_Strict):
    """Which failed items of a batch or regrade to grade again (default: every failed one)."""

    items: Optional[list[int]] = Field(None, description="item indices (the order of the batch's results)",
                                       max_length=100_000)


class StalledItem(BaseModel):
    """A running item of a batch or regrade that looks stuck, with the worker holding it."""

    index: int = Field(description="the item's index (the order of the batch's results)")
    student_id: Optional[str]
    exercise_id: Optional[str]
    filename: Optional[str]
    lease_owner: Optional[str] = Field(description="the worker holding the item (kind:host:pid:random)")
    lease_expires: Optional[float] = Field(description="POSIX time the worker's lease runs out unless renewed")
    lease_expired: bool = Field(description="true: the lease ran out, its worker is gone (the item is queued again "
                                            "at the next sweep); false: running longer than LAB_STALL_S")
    started_at: Optional[float] = Field(description="POSIX time the item was claimed")
    running_s: Optional[float] = Field(description="seconds since it was claimed")
    attempts: int = Field(description="how many times it has been claimed")
    reason: str = Field(description="why it is listed, in words")


class BatchStatus(BaseModel):
    """Progress of a batch or regrade; its results once it has ended."""

    job_id: str
    kind: str = Field(description="batch (an upload) or regrade")
    exercise_id: Optional[str]
    status: Literal["queued", "running", "done", "cancelled", "interrupted", "failed"]
    done: int = Field(description="finished items (graded or failed)")
    failed: int
    total: int
    elapsed_s: float
    remaining_s: Optional[float] = Field(description="estimate from the mean time per finished item; null if unknown")
    error: Optional[str]
    stalled: list[StalledItem] = Field(description="running items whose lease has expired or that have run longer "
                                                   "than LAB_STALL_S, lowest index first")
    recorded: Optional[int] = Field(None, description="once ended: submissions this answer recorded (0 when "
                                                      "recorded before)")
    results: Optional[list[dict[str, Any]]] = Field(None, description="once ended: one entry per file (student_id, "
                                                                      "exercise_id, filename, status, message, score, "
                                                                      "max_score)")


class RetryOut(BaseModel):
    """Failed items put back to pending and queued again."""

    job_id: str
    requeued: int = Field(description="how many items were re-queued")
    items: list[int] = Field(description="their indices")
    status: str = Field(description="the job's status now")
    status_url: str
