"""Reliability: audit entries authenticated by a key kept outside the database.

Adds ``audit_entries.mac``, the HMAC-SHA256 of each entry under the records key
(:mod:`spg.store.keys`).  Entries written before this revision keep ``NULL``; the entry recording
this migration is the first one keyed, so a verifier knows where the keyed chain starts.  The
column is added with ``ALTER TABLE`` (not a batch copy), which keeps the append-only triggers.

Revision ID: 0002_reliability
Revises: 0003_dicom
Create Date: 2026-12-17 04:45:00
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002_reliability"
down_revision: str | Sequence[str] | None = "0003_dicom"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column("audit_entries", sa.Column("mac", sa.String(length=64), nullable=True))


def downgrade() -> None:
    # SQLite (since 3.35) and PostgreSQL drop a column in place; the triggers stay.
    op.drop_column("audit_entries", "mac")
