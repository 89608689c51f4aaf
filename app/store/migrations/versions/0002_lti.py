"""The LTI 1.3 tool's tables (``app/store/lti_models.py``, issue 20): platforms, login states, used nonces,
LMS users, launch contexts and who launched them, pending deep-linking choices, the score passback queue.

Only new tables: nothing of the baseline changes, so a database at 0001 gains them in place, rows kept.
Like the baseline, this file spells the schema out instead of importing the models.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-22
"""

from __future__ import annotations

from typing import Sequence, Union

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: Union[str, Sequence[str], None] = "0001"
branch_labels: Union[str, Sequence[str], None] = None
depends_on: Union[str, Sequence[str], None] = None

#: (name, table, columns) of the non-unique indexes.
INDEXES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("ix_lti_nonces_expires_at", "lti_nonces", ("expires_at",)),
    ("ix_lti_users_student_id", "lti_users", ("student_id",)),
    ("ix_lti_states_expires_at", "lti_states", ("expires_at",)),
    ("ix_lti_states_platform_id", "lti_states", ("platform_id",)),
    ("ix_lti_deep_links_expires_at", "lti_deep_links", ("expires_at",)),
    ("ix_lti_deep_links_platform_id", "lti_deep_links", ("platform_id",)),
    ("ix_lti_launches_student_id", "lti_launches", ("student_id",)),
    ("ix_lti_passback_context_pk", "lti_passback", ("context_pk",)),
    ("ix_lti_passback_status_next", "lti_passback", ("status", "next_try_at")),
    ("ix_lti_passback_student_id", "lti_passback", ("student_id",)),
)

#: Parents before the tables whose foreign keys point at them.
TABLES = ("lti_platforms", "lti_nonces", "lti_users", "lti_states", "lti_contexts", "lti_launches",
          "lti_deep_links", "lti_passback")


def upgrade() -> None:
    op.create_table(
        "lti_platforms",
        sa.Column("id", sa.String(length=32), nullable=False),
        sa.Column("issuer", sa.String(length=255), nullable=False),
        sa.Column("client_id", sa.String(length=255), nullable=False),
        sa.Column("deployment_id", sa.String(length=255), nullable=False),
        sa.Column("auth_login_url", sa.Text(), nullable=False),
        sa.Column("auth_token_url", sa.Text(), nullable=False),
        sa.Column("key_set_url", sa.Text(), nullable=False),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("issuer", "client_id", "deployment_id", name="uq_lti_platforms_registration"),
    )
    op.create_table(
        "lti_nonces",
        sa.Column("issuer", sa.String(length=255), nullable=False),
        sa.Column("nonce", sa.String(length=255), nullable=False),
        sa.Column("expires_at", sa.Float(), nullable=False),
        sa.PrimaryKeyConstraint("issuer", "nonce"),
    )
    op.create_table(
        "lti_users",
        sa.Column("issuer", sa.String(length=255), nullable=False),
        sa.Column("sub", sa.String(length=255), nullable=False),
        sa.Column("student_id", sa.String(length=64), nullable=True),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("email", sa.String(length=320), nullable=False),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.Column("last_launch_at", sa.Float(), nullable=False),
        sa.PrimaryKeyConstraint("issuer", "sub"),
    )
    op.create_table(
        "lti_states",
        sa.Column("id", sa.String(length=64), nullable=False),
        sa.Column("nonce", sa.String(length=64), nullable=False),
        sa.Column("platform_id", sa.String(length=32), nullable=False),
        sa.Column("target_link_uri", sa.Text(), nullable=True),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.Column("expires_at", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(["platform_id"], ["lti_platforms.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_table(
        "lti_contexts",
        sa.Column("id", sa.String(length=32), nullable=False),
        sa.Column("platform_id", sa.String(length=32), nullable=False),
        sa.Column("deployment_id", sa.String(length=255), nullable=False),
        sa.Column("resource_link_id", sa.String(length=255), nullable=False),
        sa.Column("context_id", sa.String(length=255), nullable=True),
        sa.Column("context_title", sa.String(length=255), nullable=True),
        sa.Column("target_kind", sa.String(length=16), nullable=True),
        sa.Column("target_id", sa.String(length=64), nullable=True),
        sa.Column("lineitem_url", sa.Text(), nullable=True),
        sa.Column("lineitems_url", sa.Text(), nullable=True),
        sa.Column("scopes", sa.JSON(), nullable=False),
        sa.Column("updated_at", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(["platform_id"], ["lti_platforms.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("platform_id", "deployment_id", "resource_link_id", name="uq_lti_contexts_resource_link"),
    )
    op.create_table(
        "lti_launches",
        sa.Column("context_pk", sa.String(length=32), nullable=False),
        sa.Column("student_id", sa.String(length=64), nullable=False),
        sa.Column("sub", sa.String(length=255), nullable=False),
        sa.Column("last_launch_at", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(["context_pk"], ["lti_contexts.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("context_pk", "student_id"),
    )
    op.create_table(
        "lti_deep_links",
        sa.Column("id", sa.String(length=64), nullable=False),
        sa.Column("platform_id", sa.String(length=32), nullable=False),
        sa.Column("deployment_id", sa.String(length=255), nullable=False),
        sa.Column("return_url", sa.Text(), nullable=False),
        sa.Column("data", sa.JSON(), nullable=True),
        sa.Column("accept_multiple", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.Column("expires_at", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(["platform_id"], ["lti_platforms.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_table(
        "lti_passback",
        sa.Column("id", sa.String(length=32), nullable=False),
        sa.Column("context_pk", sa.String(length=32), nullable=False),
        sa.Column("submission_id", sa.String(length=36), nullable=True),
        sa.Column("student_id", sa.String(length=64), nullable=False),
        sa.Column("exercise_id", sa.String(length=64), nullable=False),
        sa.Column("sub", sa.String(length=255), nullable=False),
        sa.Column("lineitem_url", sa.Text(), nullable=False),
        sa.Column("score_given", sa.Float(), nullable=True),
        sa.Column("score_maximum", sa.Float(), nullable=True),
        sa.Column("submitted_at", sa.Float(), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("next_try_at", sa.Float(), nullable=False),
        sa.Column("last_error", sa.Text(), nullable=True),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.Column("updated_at", sa.Float(), nullable=False),
        sa.Column("sent_at", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(["context_pk"], ["lti_contexts.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
    )
    for name, table, columns in INDEXES:
        op.create_index(name, table, list(columns), unique=False)


def downgrade() -> None:
    for name, table, _ in reversed(INDEXES):
        op.drop_index(name, table_name=table)
    for name in reversed(TABLES):
        op.drop_table(name)
