"""Console users, roles and logins (docs/CONSOLE.md, "Users, roles and safety").

Passwords are hashed with argon2id (``argon2-cffi``); the store keeps the hash, never the
password.  A login is a random 256-bit token in an HttpOnly, SameSite=Strict cookie; the store
keeps its SHA-256 and a CSRF token that every state-changing request must send back in the
``X-CSRF-Token`` header.  Failed logins are rate-limited per user name and per client.
"""

from __future__ import annotations

import datetime as dt
import enum
import hashlib
import re
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

from spg.errors import InputError
from spg.store import RecordStore

__all__ = [
    "LoginRefused",
    "LoginThrottle",
    "Permission",
    "Role",
    "UserDirectory",
    "Viewer",
    "hash_password",
]

_NAME = re.compile(r"^[A-Za-z0-9._-]{1,64}$")
MIN_PASSWORD = 8


class Permission(enum.Enum):
    """What a role may do."""

    OPERATE = "operate"  #: run the stages, position, monitor, stop (therapist)
    ACCEPT = "accept"  #: accept a calibration (physicist)
    SIMULATE = "simulate"  #: the simulation panel (physicist)
    USERS = "users"  #: manage users (admin)
    RECORDS = "records"  #: read the records and verify the audit
    QA = "qa"  #: run the QA tests and acknowledge a failed run (physicist)


class Role(enum.Enum):
    """The console's roles."""

    THERAPIST = "therapist"
    PHYSICIST = "physicist"
    ADMIN = "admin"

    @property
    def permissions(self) -> frozenset[Permission]:
        """The permissions of this role."""
        p = Permission
        return {
            Role.THERAPIST: frozenset({p.OPERATE, p.RECORDS}),
            Role.PHYSICIST: frozenset({p.OPERATE, p.RECORDS, p.ACCEPT, p.SIMULATE, p.QA}),
            Role.ADMIN: frozenset({p.USERS, p.RECORDS}),
        }[self]

    @classmethod
    def parse(cls, value: str) -> Role:
        """The role called ``value`` (InputError naming the roles otherwise)."""
        try:
            return cls(value)
        except ValueError:
            roles = ", ".join(r.value for r in cls)
            raise InputError(f"unknown role {value!r} (roles: {roles})", field="role") from None


_HASHER = PasswordHasher()


def hash_password(password: str) -> str:
    """The argon2id hash of ``password`` (InputError when shorter than 8 characters)."""
    if len(password) < MIN_PASSWORD:
        raise InputError(f"a password needs at least {MIN_PASSWORD} characters", field="password")
    return _HASHER.hash(password)


class LoginRefused(Exception):
    """A login or a request was refused; ``status`` is the HTTP status to answer with."""

    def __init__(self, message: str, status: int = 401) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class Viewer:
    """Who made a request: the user, their role, the login and its CSRF token."""

    name: str
    role: Role
    login_id: int
    csrf_token: str

    def can(self, permission: Permission) -> bool:
        """Whether the viewer's role has ``permission``."""
        return permission in self.role.permissions


class LoginThrottle:
    """At most ``attempts`` failed logins per user name (``client_attempts`` per client address:
    a treatment room's workstation is shared) within ``window_s``; then refused until the
    oldest failure leaves the window.
    """

    def __init__(
        self,
        attempts: int = 5,
        window_s: float = 60.0,
        clock: Callable[[], float] = time.monotonic,
        client_attempts: int = 20,
    ) -> None:
        self.attempts = attempts
        self.client_attempts = client_attempts
        self.window_s = window_s
        self.clock = clock
        self._failures: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def _recent(self, key: str) -> deque[float]:
        now = self.clock()
        q = self._failures.setdefault(key, deque())
        while q and now - q[0] > self.window_s:
            q.popleft()
        return q

    def wait_s(self, *keys: str) -> float:
        """Seconds until a login for ``keys`` may be tried again (0 when it may now)."""
        with self._lock:
            waits = [
                self.window_s - (self.clock() - q[0])
                for k, q in ((k, self._recent(k)) for k in keys)
                if len(q) >= (self.client_attempts if k.startswith("client:") else self.attempts)
            ]
        return max(waits, default=0.0)

    def failed(self, *keys: str) -> None:
        """Count a failed login against ``keys``."""
        with self._lock:
            for k in keys:
                self._recent(k).append(self.clock())


def _sha256(token: str) -> str:
    return hashlib.sha256(token.encode("ascii", "replace")).hexdigest()


class UserDirectory:
    """Users and logins in the record store.

    Parameters
    ----------
    store : RecordStore
    session_ttl_s : float
        How long a login lasts (default 8 h: one treatment day's shift).
    clock : callable
        Wall-clock time, UTC (tests move it to expire a login).
    """

    def __init__(
        self,
        store: RecordStore,
        *,
        session_ttl_s: float = 8 * 3600.0,
        clock: Callable[[], dt.datetime] = lambda: dt.datetime.now(dt.UTC),
        throttle: LoginThrottle | None = None,
    ) -> None:
        self.store = store
        self.session_ttl_s = float(session_ttl_s)
        self.clock = clock
        self.throttle = throttle if throttle is not None else LoginThrottle()

    # ------------------------------------------------------------------ users
    def add_user(self, name: str, role: Role, password: str, *, by: str) -> int:
        """Create (or replace) user ``name``; the record names who did it."""
        if not _NAME.match(name):
            raise InputError(
                f"a user name is 1-64 letters, digits, '.', '_' or '-', got {name!r}", field="name"
            )
        return self.store.record_console_user(
            name=name, role=role.value, password_hash=hash_password(password), created_by=by
        )

    def has_users(self) -> bool:
        """Whether any active user exists (else the console offers its setup token)."""
        return any(u.active for u in self.store.console_users())

    # ------------------------------------------------------------------ logins
    def login(self, name: str, password: str, client: str) -> tuple[str, Viewer]:
        """Check the password and start a login; returns the cookie token and the viewer.

        Raises
        ------
        LoginRefused
            Wrong name or password (401; the same message for both), or too many failures
            (429).  Every refusal is audited.
        """
        keys = (f"user:{name}", f"client:{client}")
        wait = self.throttle.wait_s(*keys)
        if wait > 0:
            self._audit_failure(name, client, "rate limited")
            raise LoginRefused(f"too many failed logins: try again in {wait:.0f} s", status=429)
        user = self.store.console_user(name) if _NAME.match(name) else None
        ok = False
        if user is not None and user.active:
            try:
                ok = _HASHER.verify(user.password_hash, password)
            except (VerificationError, InvalidHashError):
                ok = False
        if not ok or user is None:
            self.throttle.failed(*keys)
            self._audit_failure(name, client, "wrong user name or password")
            raise LoginRefused("wrong user name or password")
        token = secrets.token_urlsafe(32)
        csrf = secrets.token_urlsafe(32)
        expires = self.clock() + dt.timedelta(seconds=self.session_ttl_s)
        login_id = self.store.start_console_login(
            user=user.name,
            token_sha256=_sha256(token),
            csrf_token=csrf,
            expires_at=expires,
            at=self.clock(),
        )
        self.store.record_operator_action(
            operator=user.name, action="console: login", detail={"client": client}
        )
        return token, Viewer(user.name, Role(user.role), login_id, csrf)

    def _audit_failure(self, name: str, client: str, why: str) -> None:
        self.store.record_operator_action(
            operator=name[:64] or "?",
            action="console: failed login",
            detail={"client": client, "reason": why},
        )

    def viewer(self, token: str | None) -> Viewer:
        """The viewer of a cookie token.

        Raises
        ------
        LoginRefused
            No token, an unknown or ended login, an expired one (ended and audited now), or a
            user disabled since.
        """
        if not token:
            raise LoginRefused("not logged in")
        record = self.store.console_login(_sha256(token))
        if record is None:
            raise LoginRefused("not logged in (unknown session)")
        if record.ended is not None:
            raise LoginRefused(f"the session has ended ({record.ended}): log in again")
        if self.clock() >= record.expires_at:
            self.store.end_console_login(record.id, "expired", at=self.clock())
            self.store.record_operator_action(
                operator=record.user, action="console: session expired", detail={}
            )
            raise LoginRefused("the session has expired: log in again")
        user = self.store.console_user(record.user)
        if user is None or not user.active:
            raise LoginRefused(f"user {record.user} is disabled")
        return Viewer(user.name, Role(user.role), record.id, record.csrf_token)

    def logout(self, viewer: Viewer) -> None:
        """End the viewer's login (audited)."""
        self.store.end_console_login(viewer.login_id, "logout", at=self.clock())
        self.store.record_operator_action(operator=viewer.name, action="console: logout", detail={})

    def check_csrf(self, viewer: Viewer, sent: str | None) -> None:
        """Raise (403, audited) unless ``sent`` is the viewer's CSRF token."""
        if not sent or not secrets.compare_digest(sent, viewer.csrf_token):
            self.store.record_operator_action(
                operator=viewer.name,
                action="console: request refused",
                detail={"reason": "missing or wrong CSRF token"},
            )
            raise LoginRefused("missing or wrong CSRF token", status=403)
