"""Initial schema: the treatment records of thesis chapter 8 and the hash-chained audit log.

Every table is append-only: triggers refuse UPDATE and DELETE (records are corrected by new
records, never edited), and the audit log chains every write.

Revision ID: 0001
Revises: (none)
Create Date: 2026-12-13 17:56:23.739382
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from spg.store.append_only import drop_support, refuse_changes

revision: str = "0001"
down_revision: str | Sequence[str] | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


#: Tables whose rows are never updated or deleted (every table of this revision).
APPEND_ONLY = (
    "audit_entries",
    "stations",
    "cameras",
    "calibrations",
    "calibration_checks",
    "system_checks",
    "plans",
    "plan_items",
    "positioning_runs",
    "positioning_iterations",
    "positioning_results",
    "chair_exchanges",
    "monitoring_runs",
    "monitoring_frames",
    "monitoring_events",
    "monitoring_summaries",
    "permit_changes",
    "operator_actions",
)


def upgrade() -> None:
    op.create_table(
        "audit_entries",
        sa.Column("index", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("timestamp", sa.String(length=32), nullable=False),
        sa.Column("kind", sa.String(length=64), nullable=False),
        sa.Column("payload", sa.JSON(), nullable=False),
        sa.Column("previous", sa.String(length=64), nullable=False),
        sa.Column("hash", sa.String(length=64), nullable=False),
        sa.PrimaryKeyConstraint("index", name=op.f("pk_audit_entries")),
        sa.UniqueConstraint("hash", name=op.f("uq_audit_entries_hash")),
    )
    op.create_table(
        "calibration_checks",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("calibration_ids", sa.JSON(), nullable=False),
        sa.Column("discrepancies_mm", sa.JSON(), nullable=False),
        sa.Column("rmse_mm", sa.Float(), nullable=False),
        sa.Column("max_mm", sa.Float(), nullable=False),
        sa.Column("limit_mm", sa.Float(), nullable=False),
        sa.Column("passed", sa.Boolean(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_calibration_checks")),
    )
    op.create_table(
        "cameras",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_cameras")),
        sa.UniqueConstraint("name", name=op.f("uq_cameras_name")),
    )
    op.create_table(
        "operator_actions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("operator", sa.String(length=128), nullable=False),
        sa.Column("action", sa.String(length=128), nullable=False),
        sa.Column("detail", sa.JSON(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_operator_actions")),
    )
    op.create_table(
        "plans",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("patient_id", sa.String(length=128), nullable=False),
        sa.Column("source", sa.Text(), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_plans")),
    )
    op.create_table(
        "stations",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_stations")),
        sa.UniqueConstraint("name", name=op.f("uq_stations_name")),
    )
    op.create_table(
        "system_checks",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("calibration_ids", sa.JSON(), nullable=False),
        sa.Column("discrepancies_mm", sa.JSON(), nullable=False),
        sa.Column("max_mm", sa.Float(), nullable=False),
        sa.Column("limit_mm", sa.Float(), nullable=False),
        sa.Column("passed", sa.Boolean(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_system_checks")),
    )
    op.create_table(
        "calibrations",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("camera_id", sa.Integer(), nullable=False),
        sa.Column("station_id", sa.Integer(), nullable=False),
        sa.Column("channel", sa.Integer(), nullable=True),
        sa.Column("threshold", sa.Integer(), nullable=True),
        sa.Column("parameters", sa.JSON(), nullable=False),
        sa.Column("std_devs", sa.JSON(), nullable=False),
        sa.Column("points", sa.JSON(), nullable=False),
        sa.Column("sigma0_mm", sa.Float(), nullable=True),
        sa.Column("dof", sa.Integer(), nullable=False),
        sa.Column("iterations", sa.Integer(), nullable=False),
        sa.Column("accepted", sa.Boolean(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.Column("details", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["camera_id"], ["cameras.id"], name=op.f("fk_calibrations_camera_id_cameras")
        ),
        sa.ForeignKeyConstraint(
            ["station_id"], ["stations.id"], name=op.f("fk_calibrations_station_id_stations")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_calibrations")),
    )
    with op.batch_alter_table("calibrations", schema=None) as batch_op:
        batch_op.create_index("ix_calibrations_station", ["station_id"], unique=False)

    op.create_table(
        "plan_items",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("plan_id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("x_mm", sa.Float(), nullable=False),
        sa.Column("y_mm", sa.Float(), nullable=False),
        sa.Column("z_mm", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(
            ["plan_id"], ["plans.id"], name=op.f("fk_plan_items_plan_id_plans")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_plan_items")),
        sa.UniqueConstraint("plan_id", "name", name=op.f("uq_plan_items_plan_id_name")),
    )
    op.create_table(
        "positioning_runs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("plan_id", sa.Integer(), nullable=False),
        sa.Column("system_check_id", sa.Integer(), nullable=False),
        sa.Column("entry_point", sa.String(length=64), nullable=False),
        sa.Column("tolerance_mm", sa.Float(), nullable=False),
        sa.Column("tolerance_deg", sa.Float(), nullable=False),
        sa.Column("max_iterations", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["plan_id"], ["plans.id"], name=op.f("fk_positioning_runs_plan_id_plans")
        ),
        sa.ForeignKeyConstraint(
            ["system_check_id"],
            ["system_checks.id"],
            name=op.f("fk_positioning_runs_system_check_id_system_checks"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_positioning_runs")),
    )
    op.create_table(
        "chair_exchanges",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("positioning_run_id", sa.Integer(), nullable=True),
        sa.Column("sequence", sa.Integer(), nullable=False),
        sa.Column("sent_at", sa.String(length=32), nullable=False),
        sa.Column("sent", sa.Text(), nullable=False),
        sa.Column("received_at", sa.String(length=32), nullable=True),
        sa.Column("received", sa.Text(), nullable=True),
        sa.Column("status", sa.String(length=64), nullable=False),
        sa.ForeignKeyConstraint(
            ["positioning_run_id"],
            ["positioning_runs.id"],
            name=op.f("fk_chair_exchanges_positioning_run_id_positioning_runs"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_chair_exchanges")),
    )
    op.create_table(
        "monitoring_runs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("positioning_run_id", sa.Integer(), nullable=True),
        sa.Column("calibration_ids", sa.JSON(), nullable=False),
        sa.Column("targets", sa.JSON(), nullable=False),
        sa.Column("tolerance_mm", sa.Float(), nullable=False),
        sa.Column("settings", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["positioning_run_id"],
            ["positioning_runs.id"],
            name=op.f("fk_monitoring_runs_positioning_run_id_positioning_runs"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_monitoring_runs")),
    )
    op.create_table(
        "positioning_iterations",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("transform_sigma0_mm", sa.Float(), nullable=False),
        sa.Column("scale", sa.Float(), nullable=False),
        sa.Column("reference_residuals_mm", sa.JSON(), nullable=False),
        sa.Column("tumour_beam_mm", sa.JSON(), nullable=False),
        sa.Column("entry_beam_mm", sa.JSON(), nullable=False),
        sa.Column("tumour_error_mm", sa.Float(), nullable=False),
        sa.Column("entry_axis_error_deg", sa.Float(), nullable=False),
        sa.Column("within_tolerance", sa.Boolean(), nullable=False),
        sa.Column("move_translation_mm", sa.JSON(none_as_null=True), nullable=True),
        sa.Column("move_alpha_deg", sa.Float(), nullable=True),
        sa.Column("move_beta_deg", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(
            ["run_id"],
            ["positioning_runs.id"],
            name=op.f("fk_positioning_iterations_run_id_positioning_runs"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_positioning_iterations")),
        sa.UniqueConstraint(
            "run_id", "number", name=op.f("uq_positioning_iterations_run_id_number")
        ),
    )
    op.create_table(
        "positioning_results",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("outcome", sa.String(length=16), nullable=False),
        sa.Column("iterations", sa.Integer(), nullable=False),
        sa.Column("tumour_error_mm", sa.Float(), nullable=True),
        sa.Column("entry_axis_error_deg", sa.Float(), nullable=True),
        sa.Column("collimator_deg", sa.Float(), nullable=True),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.ForeignKeyConstraint(
            ["run_id"],
            ["positioning_runs.id"],
            name=op.f("fk_positioning_results_run_id_positioning_runs"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_positioning_results")),
        sa.UniqueConstraint("run_id", name=op.f("uq_positioning_results_run_id")),
    )
    op.create_table(
        "monitoring_events",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("monitoring_id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("frame", sa.Integer(), nullable=True),
        sa.Column("kind", sa.String(length=64), nullable=False),
        sa.Column("detail", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["monitoring_id"],
            ["monitoring_runs.id"],
            name=op.f("fk_monitoring_events_monitoring_id_monitoring_runs"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_monitoring_events")),
    )
    op.create_table(
        "monitoring_frames",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("monitoring_id", sa.Integer(), nullable=False),
        sa.Column("frame", sa.Integer(), nullable=False),
        sa.Column("timestamp_s", sa.Float(), nullable=False),
        sa.Column("processing_ms", sa.Float(), nullable=False),
        sa.Column("max_displacement_mm", sa.Float(), nullable=True),
        sa.Column("tumour_displacement_mm", sa.Float(), nullable=True),
        sa.Column("entry_displacement_mm", sa.Float(), nullable=True),
        sa.Column("permit", sa.String(length=3), nullable=False),
        sa.Column("fault", sa.String(length=64), nullable=True),
        sa.ForeignKeyConstraint(
            ["monitoring_id"],
            ["monitoring_runs.id"],
            name=op.f("fk_monitoring_frames_monitoring_id_monitoring_runs"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_monitoring_frames")),
    )
    with op.batch_alter_table("monitoring_frames", schema=None) as batch_op:
        batch_op.create_index(
            "ix_monitoring_frames_run_frame", ["monitoring_id", "frame"], unique=False
        )

    op.create_table(
        "monitoring_summaries",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("monitoring_id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("end", sa.String(length=16), nullable=False),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.Column("frames", sa.Integer(), nullable=False),
        sa.Column("processing_ms_p50", sa.Float(), nullable=True),
        sa.Column("processing_ms_p99", sa.Float(), nullable=True),
        sa.Column("max_displacement_mm", sa.Float(), nullable=True),
        sa.Column("beam_off_frame", sa.Integer(), nullable=True),
        sa.Column("details", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["monitoring_id"],
            ["monitoring_runs.id"],
            name=op.f("fk_monitoring_summaries_monitoring_id_monitoring_runs"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_monitoring_summaries")),
        sa.UniqueConstraint("monitoring_id", name=op.f("uq_monitoring_summaries_monitoring_id")),
    )
    op.create_table(
        "permit_changes",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("monitoring_id", sa.Integer(), nullable=True),
        sa.Column("frame", sa.Integer(), nullable=True),
        sa.Column("state", sa.String(length=3), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(
            ["monitoring_id"],
            ["monitoring_runs.id"],
            name=op.f("fk_permit_changes_monitoring_id_monitoring_runs"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_permit_changes")),
    )
    for table in APPEND_ONLY:
        refuse_changes(table)


def downgrade() -> None:
    # Dropping a table drops its triggers; the shared trigger function goes last.
    op.drop_table("permit_changes")
    op.drop_table("monitoring_summaries")
    with op.batch_alter_table("monitoring_frames", schema=None) as batch_op:
        batch_op.drop_index("ix_monitoring_frames_run_frame")

    op.drop_table("monitoring_frames")
    op.drop_table("monitoring_events")
    op.drop_table("positioning_results")
    op.drop_table("positioning_iterations")
    op.drop_table("monitoring_runs")
    op.drop_table("chair_exchanges")
    op.drop_table("positioning_runs")
    op.drop_table("plan_items")
    with op.batch_alter_table("calibrations", schema=None) as batch_op:
        batch_op.drop_index("ix_calibrations_station")

    op.drop_table("calibrations")
    op.drop_table("system_checks")
    op.drop_table("stations")
    op.drop_table("plans")
    op.drop_table("operator_actions")
    op.drop_table("cameras")
    op.drop_table("calibration_checks")
    op.drop_table("audit_entries")
    drop_support()
