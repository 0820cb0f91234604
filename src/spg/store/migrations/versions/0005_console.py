"""The operator console's users and logins (``spg console``, ``spg users add``).

Append-only like every SPG table: a user's new password, role or deactivation is a new row; a
login's end is a row of its own.

Revision ID: 0005_console
Revises: 0004_qa
Create Date: 2026-12-17 05:00:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from spg.store.append_only import refuse_changes

revision: str = "0005_console"
down_revision: str | Sequence[str] | None = "0004_qa"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

APPEND_ONLY = ("console_users", "console_sessions", "console_session_ends")


def upgrade() -> None:
    op.create_table(
        "console_users",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("password_hash", sa.Text(), nullable=False),
        sa.Column("active", sa.Boolean(), nullable=False),
        sa.Column("created_by", sa.String(length=128), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_console_users")),
    )
    op.create_index(op.f("ix_console_users_name"), "console_users", ["name"], unique=False)
    op.create_table(
        "console_sessions",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("user", sa.String(length=64), nullable=False),
        sa.Column("token_sha256", sa.String(length=64), nullable=False),
        sa.Column("csrf_token", sa.String(length=64), nullable=False),
        sa.Column("expires_at", sa.String(length=32), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_console_sessions")),
        sa.UniqueConstraint("token_sha256", name=op.f("uq_console_sessions_token_sha256")),
    )
    op.create_table(
        "console_session_ends",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.String(length=32), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.ForeignKeyConstraint(
            ["session_id"],
            ["console_sessions.id"],
            name=op.f("fk_console_session_ends_session_id_console_sessions"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_console_session_ends")),
        sa.UniqueConstraint("session_id", name=op.f("uq_console_session_ends_session_id")),
    )
    for table in APPEND_ONLY:
        refuse_changes(table)


def downgrade() -> None:
    # Dropping a table drops its triggers.
    op.drop_table("console_session_ends")
    op.drop_table("console_sessions")
    op.drop_index(op.f("ix_console_users_name"), table_name="console_users")
    op.drop_table("console_users")
