"""DICOM and IEC 61217: the table-top terms of every chair move, the DICOM UIDs of imported plans.

Two new append-only tables (issue 12); existing tables are unchanged, so the audit digests of
rows written before this revision still verify.

Revision ID: 0003_dicom
Revises: 0006_clinic (after the QA and clinic tables on main; the ids are names, not an order)
Create Date: 2026-12-17 05:00:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from spg.store.append_only import refuse_changes

revision: str = "0003_dicom"
down_revision: str | Sequence[str] | None = "0006_clinic"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

APPEND_ONLY = ("table_top_corrections", "plan_dicom")


def upgrade() -> None:
    op.create_table(
        "table_top_corrections",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("iteration_id", sa.Integer(), nullable=False),
        sa.Column("lateral_mm", sa.Float(), nullable=False),
        sa.Column("longitudinal_mm", sa.Float(), nullable=False),
        sa.Column("vertical_mm", sa.Float(), nullable=False),
        sa.Column("pitch_deg", sa.Float(), nullable=False),
        sa.Column("roll_deg", sa.Float(), nullable=False),
        sa.Column("rotation_deg", sa.Float(), nullable=False),
        sa.Column("beam_line_gantry_deg", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(
            ["iteration_id"],
            ["positioning_iterations.id"],
            name=op.f("fk_table_top_corrections_iteration_id_positioning_iterations"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_table_top_corrections")),
        sa.UniqueConstraint("iteration_id", name=op.f("uq_table_top_corrections_iteration_id")),
    )
    op.create_table(
        "plan_dicom",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("plan_id", sa.Integer(), nullable=False),
        sa.Column("key", sa.String(length=64), nullable=False),
        sa.Column("value", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(
            ["plan_id"], ["plans.id"], name=op.f("fk_plan_dicom_plan_id_plans")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_plan_dicom")),
        sa.UniqueConstraint("plan_id", "key", name=op.f("uq_plan_dicom_plan_id_key")),
    )
    for table in APPEND_ONLY:
        refuse_changes(table)


def downgrade() -> None:
    # Dropping a table drops its triggers.
    op.drop_table("plan_dicom")
    op.drop_table("table_top_corrections")
