"""Per-student variants (issue 15): ``assignments.variants`` (off for every existing assignment) and
``submissions.variant`` (the numbers a submission was graded with; null, the book's, for existing rows).

Only new columns, so a database at 0002 gains them in place, rows kept. A column already there is left
alone (as the baseline does), so a database whose tables were made from these models before it was adopted
by the migrations upgrades too.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-22
"""

from __future__ import annotations

from typing import Sequence, Union

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: Union[str, Sequence[str], None] = "0002"
branch_labels: Union[str, Sequence[str], None] = None
depends_on: Union[str, Sequence[str], None] = None


def _columns() -> tuple[tuple[str, sa.Column], ...]:
    # sa.false() renders as 0 on SQLite and false on PostgreSQL (a literal 0 is refused for a boolean there)
    return (("assignments", sa.Column("variants", sa.Boolean(), server_default=sa.false(), nullable=False)),
            ("submissions", sa.Column("variant", sa.JSON(), nullable=True)))


def upgrade() -> None:
    insp = sa.inspect(op.get_bind())
    for table, column in _columns():
        if column.name not in {c["name"] for c in insp.get_columns(table)}:
            with op.batch_alter_table(table, schema=None) as batch_op:
                batch_op.add_column(column)


def downgrade() -> None:
    with op.batch_alter_table("submissions", schema=None) as batch_op:
        batch_op.drop_column("variant")
    with op.batch_alter_table("assignments", schema=None) as batch_op:
        batch_op.drop_column("variants")
