"""Console users: argon2 hashes, roles, logins that expire, CSRF tokens and the throttle."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pytest

from spg.console.users import (
    LoginRefused,
    LoginThrottle,
    Permission,
    Role,
    UserDirectory,
    hash_password,
)
from spg.errors import InputError
from spg.store import RecordStore


class Clock:
    def __init__(self) -> None:
        self.now = dt.datetime(2026, 12, 17, 8, 0, tzinfo=dt.UTC)

    def __call__(self) -> dt.datetime:
        return self.now


@pytest.fixture
def directory(tmp_path: Path):
    clock = Clock()
    with RecordStore.open(tmp_path / "records.sqlite") as store:
        users = UserDirectory(store, session_ttl_s=60.0, clock=clock)
        users.add_user("terry", Role.THERAPIST, "long enough", by="test")
        yield users, clock, store


def test_password_is_hashed_with_argon2_and_never_stored():
    h = hash_password("long enough")
    assert h.startswith("$argon2id$") and "long enough" not in h
    assert hash_password("long enough") != h  # salted
    with pytest.raises(InputError, match="at least 8"):
        hash_password("short")


def test_roles_and_their_permissions():
    assert Permission.ACCEPT not in Role.THERAPIST.permissions
    assert {Permission.ACCEPT, Permission.SIMULATE} <= Role.PHYSICIST.permissions
    assert Permission.USERS in Role.ADMIN.permissions
    assert Permission.OPERATE not in Role.ADMIN.permissions
    assert Permission.QA in Role.PHYSICIST.permissions  # run QA, acknowledge a failed run
    assert Permission.QA not in Role.THERAPIST.permissions | Role.ADMIN.permissions
    with pytest.raises(InputError, match="roles: therapist, physicist, admin"):
        Role.parse("surgeon")


def test_login_expiry_and_logout(directory):
    users, clock, store = directory
    token, viewer = users.login("terry", "long enough", "127.0.0.1")
    assert users.viewer(token) == viewer
    assert store.console_login(token) is None  # only the SHA-256 is stored
    users.check_csrf(viewer, viewer.csrf_token)
    with pytest.raises(LoginRefused, match="CSRF") as refused:
        users.check_csrf(viewer, "forged")
    assert refused.value.status == 403
    clock.now += dt.timedelta(seconds=61)
    with pytest.raises(LoginRefused, match="expired"):
        users.viewer(token)
    with pytest.raises(LoginRefused, match="ended"):
        users.viewer(token)
    clock.now += dt.timedelta(seconds=1)
    token, viewer = users.login("terry", "long enough", "127.0.0.1")
    users.logout(viewer)
    with pytest.raises(LoginRefused, match=r"ended \(logout\)"):
        users.viewer(token)
    done = [a.action for a in store.operator_actions()]
    assert done.count("console: login") == 2
    assert "console: session expired" in done and "console: logout" in done
    assert "console: request refused" in done
    assert store.verify().ok


def test_wrong_password_unknown_user_and_disabled_user_are_refused_alike(directory):
    users, _, store = directory
    for name, password in (("terry", "wrong password"), ("nobody", "long enough")):
        with pytest.raises(LoginRefused, match=r"^wrong user name or password$"):
            users.login(name, password, "10.0.0.9")
    store.record_console_user(
        name="terry",
        role="therapist",
        password_hash=hash_password("x" * 8),
        active=False,
        created_by="test",
    )
    with pytest.raises(LoginRefused, match="wrong user name or password"):
        users.login("terry", "x" * 8, "10.0.0.9")
    failed = [a for a in store.operator_actions() if a.action == "console: failed login"]
    assert [a.operator for a in failed] == ["terry", "nobody", "terry"]
    with pytest.raises(InputError, match="user name"):
        users.add_user("bad name!", Role.ADMIN, "long enough", by="test")


def test_throttle_per_user_and_per_client():
    now = [0.0]
    throttle = LoginThrottle(attempts=3, window_s=10.0, clock=lambda: now[0], client_attempts=5)
    for _ in range(3):
        throttle.failed("user:a", "client:x")
    assert throttle.wait_s("user:a", "client:x") == pytest.approx(10.0)
    assert throttle.wait_s("user:b", "client:x") == 0.0  # the shared workstation still works
    for _ in range(2):
        throttle.failed("user:b", "client:x")
    assert throttle.wait_s("user:c", "client:x") > 0.0
    now[0] = 10.5
    assert throttle.wait_s("user:a", "client:x") == 0.0


def test_the_throttle_refuses_with_429(directory):
    users, _, _ = directory
    for _ in range(5):
        with pytest.raises(LoginRefused):
            users.login("terry", "wrong password", "10.0.0.7")
    with pytest.raises(LoginRefused, match="too many failed logins") as refused:
        users.login("terry", "long enough", "10.0.0.7")
    assert refused.value.status == 429
