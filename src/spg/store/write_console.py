"""Records of the operator console: its users and their logins (docs/CONSOLE.md).

The store keeps what the console needs to authenticate and what the audit must show; it hashes
nothing itself and never sees a password: the console hands it an argon2 hash
(:mod:`spg.console.users`) and the SHA-256 of a session token.  Like every record, users and
logins are never changed: a new row for a user replaces the previous one, a login ends by a
:class:`~spg.store.db.ConsoleSessionEnd` row.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from sqlalchemy import func, select

from spg.store import db
from spg.store.convert import text
from spg.store.core import StoreCore

__all__ = ["ConsoleLoginRecord", "ConsoleUserRecord", "ConsoleWrites"]


@dataclass(frozen=True)
class ConsoleUserRecord:
    """The current row of a console user."""

    id: int
    created_at: dt.datetime
    name: str
    role: str
    password_hash: str
    active: bool
    created_by: str


@dataclass(frozen=True)
class ConsoleLoginRecord:
    """A console login; ``ended`` is the reason it ended, ``None`` while it may be used."""

    id: int
    created_at: dt.datetime
    user: str
    csrf_token: str
    expires_at: dt.datetime
    ended: str | None


def _user(row: db.ConsoleUser) -> ConsoleUserRecord:
    return ConsoleUserRecord(
        row.id, row.created_at, row.name, row.role, row.password_hash, row.active, row.created_by
    )


class ConsoleWrites(StoreCore):
    """Record and read methods for the console's users and logins."""

    def record_console_user(
        self,
        *,
        name: str,
        role: str,
        password_hash: str,
        active: bool = True,
        created_by: str,
        at: dt.datetime | None = None,
    ) -> int:
        """Record a user (or a new version of one: password, role, ``active``); returns its id."""
        who = text(name, "name", max_length=64)
        now = self._now(at)
        with self._write("console user") as session:
            row = db.ConsoleUser(
                created_at=now,
                name=who,
                role=text(role, "role", max_length=16),
                password_hash=text(password_hash, "password_hash"),
                active=bool(active),
                created_by=text(created_by, "created_by", max_length=128),
            )
            rows = [self._add(session, row)]
            self._audit(
                session,
                "console_user",
                {"id": row.id, "name": who, "role": role, "active": bool(active), "by": created_by},
                rows,
            )
            return row.id

    def console_user(self, name: str) -> ConsoleUserRecord | None:
        """The current version of user ``name`` (``None`` if there never was one)."""
        with self._read() as session:
            row = session.scalars(
                select(db.ConsoleUser)
                .where(db.ConsoleUser.name == name)
                .order_by(db.ConsoleUser.id.desc())
                .limit(1)
            ).first()
            return None if row is None else _user(row)

    def console_users(self) -> tuple[ConsoleUserRecord, ...]:
        """The current version of every user, by name."""
        with self._read() as session:
            latest = (
                select(func.max(db.ConsoleUser.id)).group_by(db.ConsoleUser.name).scalar_subquery()
            )
            rows = session.scalars(
                select(db.ConsoleUser)
                .where(db.ConsoleUser.id.in_(latest))
                .order_by(db.ConsoleUser.name)
            )
            return tuple(_user(r) for r in rows)

    def start_console_login(
        self,
        *,
        user: str,
        token_sha256: str,
        csrf_token: str,
        expires_at: dt.datetime,
        at: dt.datetime | None = None,
    ) -> int:
        """Record a login of ``user`` (the token's SHA-256, never the token); returns its id."""
        who = text(user, "user", max_length=64)
        now = self._now(at)
        with self._write("console login") as session:
            row = db.ConsoleSession(
                created_at=now,
                user=who,
                token_sha256=text(token_sha256, "token_sha256", max_length=64),
                csrf_token=text(csrf_token, "csrf_token", max_length=64),
                expires_at=self._now(expires_at, "expires_at"),
            )
            rows = [self._add(session, row)]
            self._audit(session, "console_login", {"id": row.id, "user": who}, rows)
            return row.id

    def end_console_login(
        self, login_id: int, reason: str, *, at: dt.datetime | None = None
    ) -> None:
        """End login ``login_id`` (logout, expiry); ending an ended login changes nothing."""
        now = self._now(at)
        with self._write("console logout") as session:
            done = session.scalars(
                select(db.ConsoleSessionEnd.id).where(db.ConsoleSessionEnd.session_id == login_id)
            ).first()
            if done is not None:
                return
            row = db.ConsoleSessionEnd(
                created_at=now, session_id=int(login_id), reason=text(reason, "reason")
            )
            rows = [self._add(session, row)]
            self._audit(session, "console_logout", {"session": login_id, "reason": reason}, rows)

    def console_login(self, token_sha256: str) -> ConsoleLoginRecord | None:
        """The login whose token has SHA-256 ``token_sha256`` (``None`` if unknown)."""
        with self._read() as session:
            row = session.scalars(
                select(db.ConsoleSession).where(db.ConsoleSession.token_sha256 == token_sha256)
            ).first()
            if row is None:
                return None
            end = session.scalars(
                select(db.ConsoleSessionEnd.reason).where(db.ConsoleSessionEnd.session_id == row.id)
            ).first()
            return ConsoleLoginRecord(
                row.id, row.created_at, row.user, row.csrf_token, row.expires_at, end
            )
