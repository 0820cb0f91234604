"""The clinic: patients -> plans -> fields -> fractions, and who positioned which field.

New tables only (a column added to an existing table would change the digests of its stored
rows and break the audit of every older record).  Plans recorded before this revision keep no
patient link; they are still listed by their ``patient_id`` text.

Revision ID: 0006_clinic
Revises: 0004_qa
Create Date: 2026-12-17 05:20:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from spg.store.append_only import refuse_changes

revision: str = "0006_clinic"
down_revision: str | Sequence[str] | None = "0005_console"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TABLES = ("patients", "patient_plans", "fields", "fractions", "field_positionings")


def _id() -> sa.Column[int]:
    return sa.Column("id", sa.Integer(), nullable=False)


def _created() -> sa.Column[str]:
    return sa.Column("created_at", sa.String(length=32), nullable=False)


def _fk(table: str, column: str, target: str) -> sa.ForeignKeyConstraint:
    return sa.ForeignKeyConstraint(
        [column], [f"{target}.id"], name=op.f(f"fk_{table}_{column}_{target}")
    )


def upgrade() -> None:
    op.create_table(
        "patients",
        _id(),
        _created(),
        sa.Column("identifier", sa.String(length=128), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_patients")),
        sa.UniqueConstraint("identifier", name=op.f("uq_patients_identifier")),
    )
    op.create_table(
        "patient_plans",
        _id(),
        _created(),
        sa.Column("patient_id", sa.Integer(), nullable=False),
        sa.Column("plan_id", sa.Integer(), nullable=False),
        sa.Column("fingerprint", sa.String(length=64), nullable=False),
        _fk("patient_plans", "patient_id", "patients"),
        _fk("patient_plans", "plan_id", "plans"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_patient_plans")),
        sa.UniqueConstraint("plan_id", name=op.f("uq_patient_plans_plan_id")),
    )
    op.create_index(
        "ix_patient_plans_patient_fingerprint",
        "patient_plans",
        ["patient_id", "fingerprint"],
        unique=False,
    )
    op.create_table(
        "fields",
        _id(),
        _created(),
        sa.Column("plan_id", sa.Integer(), nullable=False),
        sa.Column("entry_point", sa.String(length=64), nullable=False),
        _fk("fields", "plan_id", "plans"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_fields")),
        sa.UniqueConstraint("plan_id", "entry_point", name=op.f("uq_fields_plan_id_entry_point")),
    )
    op.create_table(
        "fractions",
        _id(),
        _created(),
        sa.Column("plan_id", sa.Integer(), nullable=False),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("room", sa.String(length=128), nullable=False),
        sa.Column("operator", sa.String(length=128), nullable=False),
        _fk("fractions", "plan_id", "plans"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_fractions")),
        sa.UniqueConstraint("plan_id", "number", name=op.f("uq_fractions_plan_id_number")),
    )
    op.create_table(
        "field_positionings",
        _id(),
        _created(),
        sa.Column("fraction_id", sa.Integer(), nullable=False),
        sa.Column("field_id", sa.Integer(), nullable=False),
        sa.Column("positioning_run_id", sa.Integer(), nullable=False),
        sa.Column("operator", sa.String(length=128), nullable=False),
        _fk("field_positionings", "fraction_id", "fractions"),
        _fk("field_positionings", "field_id", "fields"),
        _fk("field_positionings", "positioning_run_id", "positioning_runs"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_field_positionings")),
        sa.UniqueConstraint(
            "positioning_run_id", name=op.f("uq_field_positionings_positioning_run_id")
        ),
    )
    for table in TABLES:
        refuse_changes(table)


def downgrade() -> None:
    # Dropping a table drops its triggers (the shared PostgreSQL function stays for 0001's).
    op.drop_table("field_positionings")
    op.drop_table("fractions")
    op.drop_table("fields")
    op.drop_index("ix_patient_plans_patient_fingerprint", table_name="patient_plans")
    op.drop_table("patient_plans")
    op.drop_table("patients")
