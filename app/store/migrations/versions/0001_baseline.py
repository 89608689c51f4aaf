"""Baseline: the store's schema as the last release before migrations made it (``Base.metadata.create_all``).

A fresh database gets every table here. A database made before migrations (the tables exist, there is no
``alembic_version``) is *adopted*: the tables it lacks are created (``job_capabilities`` and ``store_probe``
came after the first release), the columns of later releases that the old ``Store.create_all`` added by
hand (``jobs.backend``, ``job_items.lease_owner``, ``job_items.lease_expires``) are added when missing, and
so are missing indexes. Nothing is dropped or rewritten, so every row stays. Alembic then records this
revision and runs the later ones.

This file is frozen: it spells the schema out instead of importing the models, which will change.

Revision ID: 0001
Revises:
Create Date: 2026-12-22
"""

from __future__ import annotations

from typing import Callable, Sequence, Union

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: Union[str, Sequence[str], None] = None
branch_labels: Union[str, Sequence[str], None] = None
depends_on: Union[str, Sequence[str], None] = None


def _jobs() -> None:
    op.create_table(
        "jobs",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("task", sa.String(length=200), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("spec", sa.JSON(), nullable=False),
        sa.Column("total", sa.Integer(), nullable=False),
        sa.Column("done", sa.Integer(), nullable=False),
        sa.Column("failed", sa.Integer(), nullable=False),
        sa.Column("time_limit_s", sa.Float(), nullable=True),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.Column("started_at", sa.Float(), nullable=True),
        sa.Column("finished_at", sa.Float(), nullable=True),
        sa.Column("updated_at", sa.Float(), nullable=False),
        sa.Column("elapsed_s", sa.Float(), nullable=False),
        sa.Column("segment_started_at", sa.Float(), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("backend", sa.String(length=16), nullable=True),
        sa.PrimaryKeyConstraint("id"),
    )


def _job_items() -> None:
    op.create_table(
        "job_items",
        sa.Column("job_id", sa.String(length=36), nullable=False),
        sa.Column("idx", sa.Integer(), nullable=False),
        sa.Column("params", sa.JSON(), nullable=False),
        sa.Column("payload", sa.JSON(), nullable=False),
        sa.Column("status", sa.String(length=24), nullable=False),
        sa.Column("message", sa.Text(), nullable=False),
        sa.Column("t_stop", sa.Float(), nullable=True),
        sa.Column("metrics", sa.JSON(), nullable=True),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("started_at", sa.Float(), nullable=True),
        sa.Column("finished_at", sa.Float(), nullable=True),
        sa.Column("lease_owner", sa.String(length=128), nullable=True),
        sa.Column("lease_expires", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("job_id", "idx"),
    )


def _job_capabilities() -> None:
    op.create_table(
        "job_capabilities",
        sa.Column("job_id", sa.String(length=64), nullable=False),
        sa.Column("digest", sa.String(length=64), nullable=False),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("job_id"),
    )


def _store_probe() -> None:
    op.create_table(
        "store_probe",
        sa.Column("key", sa.String(length=32), nullable=False),
        sa.Column("written_at", sa.Float(), nullable=False),
        sa.Column("writer", sa.String(length=64), nullable=False),
        sa.PrimaryKeyConstraint("key"),
    )


def _students() -> None:
    op.create_table(
        "students",
        sa.Column("student_id", sa.String(length=64), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("last_name", sa.String(length=200), nullable=False),
        sa.Column("first_name", sa.String(length=200), nullable=False),
        sa.Column("email", sa.String(length=320), nullable=False),
        sa.Column("code_hash", sa.String(length=300), nullable=False),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.PrimaryKeyConstraint("student_id"),
    )


def _sessions() -> None:
    op.create_table(
        "sessions",
        sa.Column("id", sa.String(length=64), nullable=False),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("student_id", sa.String(length=64), nullable=True),
        sa.Column("csrf_token", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.Column("expires_at", sa.Float(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
    )


def _api_tokens() -> None:
    op.create_table(
        "api_tokens",
        sa.Column("id", sa.String(length=64), nullable=False),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("student_id", sa.String(length=64), nullable=True),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.Column("expires_at", sa.Float(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
    )


def _assignments() -> None:
    op.create_table(
        "assignments",
        sa.Column("id", sa.String(length=64), nullable=False),
        sa.Column("title", sa.String(length=200), nullable=False),
        sa.Column("exercises", sa.JSON(), nullable=False),
        sa.Column("due_at", sa.Float(), nullable=False),
        sa.Column("late_per_day", sa.Float(), nullable=False),
        sa.Column("late_max_days", sa.Integer(), nullable=True),
        sa.Column("submission_limit", sa.Integer(), nullable=True),
        sa.Column("counts", sa.String(length=8), nullable=False),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
    )


def _submissions() -> None:
    op.create_table(
        "submissions",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("exercise_id", sa.String(length=64), nullable=False),
        sa.Column("student_id", sa.String(length=64), nullable=False),
        sa.Column("submitted_at", sa.Float(), nullable=False),
        sa.Column("graded_at", sa.Float(), nullable=False),
        sa.Column("score", sa.Float(), nullable=False),
        sa.Column("max_score", sa.Float(), nullable=False),
        sa.Column("source", sa.Text(), nullable=False),
        # zlib-compressed JSON (app.store.course_models.CompressedJSON): a BLOB / bytea
        sa.Column("report", sa.LargeBinary(), nullable=False),
        sa.Column("origin", sa.String(length=16), nullable=False),
        sa.Column("batch_job_id", sa.String(length=36), nullable=True),
        sa.Column("batch_idx", sa.Integer(), nullable=True),
        sa.Column("regraded", sa.Boolean(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("batch_job_id", "batch_idx", name="uq_submissions_batch_item"),
    )


def _course_jobs() -> None:
    op.create_table(
        "course_jobs",
        sa.Column("job_id", sa.String(length=36), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("exercise_id", sa.String(length=64), nullable=True),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.Column("recorded", sa.Integer(), nullable=False),
        sa.PrimaryKeyConstraint("job_id"),
    )


#: Every table, parents before the tables whose foreign keys point at them.
TABLES: tuple[tuple[str, Callable[[], None]], ...] = (
    ("jobs", _jobs), ("job_items", _job_items), ("job_capabilities", _job_capabilities),
    ("store_probe", _store_probe), ("students", _students), ("sessions", _sessions),
    ("api_tokens", _api_tokens), ("assignments", _assignments), ("submissions", _submissions),
    ("course_jobs", _course_jobs))

#: (name, table, columns) of the non-unique indexes (``index=True`` and ``Index(...)`` of the models).
INDEXES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("ix_jobs_status", "jobs", ("status",)),
    ("ix_job_items_job_status", "job_items", ("job_id", "status")),
    ("ix_job_capabilities_digest", "job_capabilities", ("digest",)),
    ("ix_sessions_expires_at", "sessions", ("expires_at",)),
    ("ix_sessions_student_id", "sessions", ("student_id",)),
    ("ix_api_tokens_student_id", "api_tokens", ("student_id",)),
    ("ix_submissions_exercise_id", "submissions", ("exercise_id",)),
    ("ix_submissions_student_exercise", "submissions", ("student_id", "exercise_id")),
)

#: Columns added after the first release, which the old ``Store.create_all`` added with ALTER TABLE to a
#: database that lacked them (all nullable, so rows already there simply get NULL).
LATE_COLUMNS: tuple[tuple[str, Callable[[], sa.Column]], ...] = (
    ("jobs", lambda: sa.Column("backend", sa.String(length=16), nullable=True)),
    ("job_items", lambda: sa.Column("lease_owner", sa.String(length=128), nullable=True)),
    ("job_items", lambda: sa.Column("lease_expires", sa.Float(), nullable=True)),
)


def upgrade() -> None:
    # Plain names: on PostgreSQL the search path is the store's schema for the migration's transaction.
    insp = sa.inspect(op.get_bind())
    existing = set(insp.get_table_names())
    for name, create in TABLES:
        if name not in existing:
            create()
    for table, make in LATE_COLUMNS:
        column = make()
        if table in existing and column.name not in {c["name"] for c in insp.get_columns(table)}:
            op.add_column(table, column)
    have = {ix["name"] for table in existing for ix in insp.get_indexes(table)}
    for name, table, columns in INDEXES:
        if name not in have:
            op.create_index(name, table, list(columns), unique=False)


def downgrade() -> None:
    for name, table, _ in reversed(INDEXES):
        op.drop_index(name, table_name=table)
    for name, _ in reversed(TABLES):
        op.drop_table(name)
