"""The QA programme: runs, their results and physicists' acknowledgements (docs/QA.md).

Append-only like every record table: triggers refuse UPDATE and DELETE.

Revision ID: 0004_qa
Revises: 0001
Create Date: 2026-12-17 05:30:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from spg.store.append_only import refuse_changes

revision: str = "0004_qa"
down_revision: str | Sequence[str] | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TABLES = ("qa_runs", "qa_results", "qa_acknowledgements")


def upgrade() -> None:
    op.create_table(
        "qa_runs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("frequency", sa.String(length=16), nullable=False),
        sa.Column("room", sa.String(length=128), nullable=False),
        sa.Column("operator", sa.String(length=128), nullable=False),
        sa.Column("simulated", sa.Boolean(), nullable=False),
        sa.Column("passed", sa.Boolean(), nullable=False),
        sa.Column("details", sa.JSON(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_qa_runs")),
    )
    op.create_table(
        "qa_results",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("passed", sa.Boolean(), nullable=False),
        sa.Column("value", sa.Float(), nullable=True),
        sa.Column("tolerance", sa.Float(), nullable=False),
        sa.Column("unit", sa.String(length=16), nullable=False),
        sa.Column("detail", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(
            ["run_id"], ["qa_runs.id"], name=op.f("fk_qa_results_run_id_qa_runs")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_qa_results")),
    )
    op.create_table(
        "qa_acknowledgements",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("physicist", sa.String(length=128), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(
            ["run_id"], ["qa_runs.id"], name=op.f("fk_qa_acknowledgements_run_id_qa_runs")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_qa_acknowledgements")),
    )
    for table in TABLES:
        refuse_changes(table)


def downgrade() -> None:
    # Dropping a table drops its triggers.
    for table in reversed(TABLES):
        op.drop_table(table)
