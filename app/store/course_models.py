"""ORM tables of course operations (students, sessions, tokens, assignments, submissions).

They share :class:`app.store.models.Base`, so one :class:`app.store.Store`
creates them with the job tables and maps them into the same PostgreSQL
schema. Times are POSIX seconds (floats), as in the job tables. Secrets are
never stored in clear: access codes are scrypt hashes, session and API
tokens SHA-256 digests of the random value the client holds.
"""

from __future__ import annotations

import json
import zlib
from typing import Any, Optional

from sqlalchemy import JSON, Boolean, Float, Index, Integer, LargeBinary, String, Text, UniqueConstraint
from sqlalchemy import false as sa_false
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import Mapped, mapped_column
from sqlalchemy.types import TypeDecorator

from app.store.models import Base

__all__ = ["CompressedJSON", "StudentRow", "SessionRow", "ApiTokenRow", "AssignmentRow", "SubmissionRow", "CourseJobRow"]


class CompressedJSON(TypeDecorator):
    """JSON stored zlib-compressed (a BLOB / bytea): graded reports are mostly plot data.

    A report of the programming exercise is about 157 kB of JSON and 46 kB
    compressed; a class of 500 students x 20 exercises x 10 submissions would
    otherwise need several GB of SQLite file.
    """

    impl = LargeBinary
    cache_ok = True

    def process_bind_param(self, value: Any, dialect: Dialect) -> bytes | None:
        if value is None:
            return None
        return zlib.compress(json.dumps(value, separators=(",", ":")).encode(), 6)

    def process_result_value(self, value: bytes | None, dialect: Dialect) -> Any:
        return None if value is None else json.loads(zlib.decompress(value))


class StudentRow(Base):
    """One student of the roster."""

    __tablename__ = "students"

    student_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(200), default="")
    last_name: Mapped[str] = mapped_column(String(200), default="")
    first_name: Mapped[str] = mapped_column(String(200), default="")
    email: Mapped[str] = mapped_column(String(320), default="")
    #: ``scrypt$n$r$p$salt_hex$hash_hex`` of the access code.
    code_hash: Mapped[str] = mapped_column(String(300))
    created_at: Mapped[float] = mapped_column(Float)


class SessionRow(Base):
    """A browser session (cookie ``lab_session``); ``id`` is the SHA-256 of the cookie value."""

    __tablename__ = "sessions"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    role: Mapped[str] = mapped_column(String(16))
    student_id: Mapped[Optional[str]] = mapped_column(String(64), nullable=True, index=True)
    csrf_token: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[float] = mapped_column(Float)
    expires_at: Mapped[float] = mapped_column(Float, index=True)


class ApiTokenRow(Base):
    """A bearer token for scripts; ``id`` is the SHA-256 of the token."""

    __tablename__ = "api_tokens"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    role: Mapped[str] = mapped_column(String(16))
    student_id: Mapped[Optional[str]] = mapped_column(String(64), nullable=True, index=True)
    created_at: Mapped[float] = mapped_column(Float)
    expires_at: Mapped[float] = mapped_column(Float)


class AssignmentRow(Base):
    """Exercises grouped with a due date, a late policy and a submission limit."""

    __tablename__ = "assignments"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    title: Mapped[str] = mapped_column(String(200))
    exercises: Mapped[Any] = mapped_column(JSON)
    due_at: Mapped[float] = mapped_column(Float)
    late_per_day: Mapped[float] = mapped_column(Float, default=0.0)
    late_max_days: Mapped[Optional[int]] = mapped_column(Integer, nullable=True)
    submission_limit: Mapped[Optional[int]] = mapped_column(Integer, nullable=True)
    counts: Mapped[str] = mapped_column(String(8), default="best")
    created_at: Mapped[float] = mapped_column(Float)
    #: Per-student numbers for its exercises with ``[variants]`` (issue 15); off: the book's numbers for all.
    variants: Mapped[bool] = mapped_column(Boolean, default=False, server_default=sa_false())


class SubmissionRow(Base):
    """One graded submission; ``report`` is the full report (instructor view)."""

    __tablename__ = "submissions"
    __table_args__ = (Index("ix_submissions_student_exercise", "student_id", "exercise_id"),
                      UniqueConstraint("batch_job_id", "batch_idx", name="uq_submissions_batch_item"))

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    exercise_id: Mapped[str] = mapped_column(String(64), index=True)
    student_id: Mapped[str] = mapped_column(String(64))
    submitted_at: Mapped[float] = mapped_column(Float)
    graded_at: Mapped[float] = mapped_column(Float)
    score: Mapped[float] = mapped_column(Float)
    max_score: Mapped[float] = mapped_column(Float)
    source: Mapped[str] = mapped_column(Text)
    report: Mapped[Any] = mapped_column(CompressedJSON)
    origin: Mapped[str] = mapped_column(String(16), default="web")
    batch_job_id: Mapped[Optional[str]] = mapped_column(String(36), nullable=True)
    batch_idx: Mapped[Optional[int]] = mapped_column(Integer, nullable=True)
    regraded: Mapped[bool] = mapped_column(Boolean, default=False)
    #: The variant's numbers it was graded with (``{name: value}``; None: the book's), kept so a regrade
    #: uses the same ones and the instructor sees them.
    variant: Mapped[Optional[Any]] = mapped_column(JSON, nullable=True)


class CourseJobRow(Base):
    """A grading job started from the instructor API (a batch upload or a regrade)."""

    __tablename__ = "course_jobs"

    job_id: Mapped[str] = mapped_column(String(36), primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))  # "batch" | "regrade"
    exercise_id: Mapped[Optional[str]] = mapped_column(String(64), nullable=True)
    created_at: Mapped[float] = mapped_column(Float)
    recorded: Mapped[int] = mapped_column(Integer, default=0)
