"""ORM tables of the job store (SQLAlchemy 2 declarative mapping).

Two tables: ``jobs`` (one row per submitted job: status, counters, timing)
and ``job_items`` (one row per run of the job: its input, status and result).
Times are POSIX seconds (floats) so that SQLite and PostgreSQL store them the
same way. Tables carry no schema name; :class:`app.store.Store` maps them into
a PostgreSQL schema when asked (``schema_translate_map``).
"""

from __future__ import annotations

from typing import Any, Optional

from sqlalchemy import JSON, Float, ForeignKey, Index, Integer, String, Text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

__all__ = ["Base", "JobRow", "JobItemRow", "StoreProbeRow", "JobCapabilityRow"]


class Base(DeclarativeBase):
    """Declarative base of the store's tables."""


class JobRow(Base):
    """One job: a batch of independent items run by a :class:`app.jobs.JobExecutor`."""

    __tablename__ = "jobs"

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    kind: Mapped[str] = mapped_column(String(32))
    task: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(16), index=True)
    spec: Mapped[Any] = mapped_column(JSON)
    total: Mapped[int] = mapped_column(Integer)
    done: Mapped[int] = mapped_column(Integer, default=0)
    failed: Mapped[int] = mapped_column(Integer, default=0)
    time_limit_s: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    created_at: Mapped[float] = mapped_column(Float)
    started_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    finished_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    updated_at: Mapped[float] = mapped_column(Float)
    #: Running time of the earlier segments (a resumed job runs in several).
    elapsed_s: Mapped[float] = mapped_column(Float, default=0.0)
    #: Start of the current running segment, None while not running.
    segment_started_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    error: Mapped[Optional[str]] = mapped_column(Text, nullable=True)
    #: Which executor runs the job's items: None or ``"local"`` (a server's process pool), ``"celery"``.
    backend: Mapped[Optional[str]] = mapped_column(String(16), nullable=True)


class JobItemRow(Base):
    """One item of a job (one simulation run of a sweep)."""

    __tablename__ = "job_items"
    __table_args__ = (Index("ix_job_items_job_status", "job_id", "status"),)

    job_id: Mapped[str] = mapped_column(String(36), ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    idx: Mapped[int] = mapped_column(Integer, primary_key=True)
    params: Mapped[Any] = mapped_column(JSON)
    payload: Mapped[Any] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(24))
    message: Mapped[str] = mapped_column(Text, default="")
    t_stop: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    metrics: Mapped[Optional[Any]] = mapped_column(JSON, nullable=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    started_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    finished_at: Mapped[Optional[float]] = mapped_column(Float, nullable=True)
    #: Who is grading the item while it is running (a worker's id), and until when its lease holds: the
    #: owner renews it while it works; an expired lease means the owner died and the item goes back to pending.
    lease_owner: Mapped[Optional[str]] = mapped_column(String(128), nullable=True)
    lease_expires: Mapped[Optional[float]] = mapped_column(Float, nullable=True)


class StoreProbeRow(Base):
    """One row the server rewrites to find out whether the database accepts writes (``/api/health``)."""

    __tablename__ = "store_probe"

    key: Mapped[str] = mapped_column(String(32), primary_key=True)
    written_at: Mapped[float] = mapped_column(Float)
    writer: Mapped[str] = mapped_column(String(64))


class JobCapabilityRow(Base):
    """The SHA-256 digest of the token that lets whoever started a job list and cancel it (the token itself
    is returned once, when the job is created). Jobs without a row (course jobs) belong to the instructor."""

    __tablename__ = "job_capabilities"

    job_id: Mapped[str] = mapped_column(String(64), ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    digest: Mapped[str] = mapped_column(String(64), index=True)
