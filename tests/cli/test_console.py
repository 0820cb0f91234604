"""``spg console`` refusals (the TLS rule) and ``spg users add``."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from spg.cli import main
from spg.cli.console import check_bind
from spg.errors import InputError
from spg.store import RecordStore


def test_other_hosts_need_tls(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["console", "--host", "0.0.0.0", "--db", str(tmp_path / "r.sqlite")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("spg: error: --host: the console listens on 0.0.0.0 only over TLS")
    assert not (tmp_path / "r.sqlite").exists()


def test_igtl_port_is_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["console", "--igtl-port", "70000", "--db", str(tmp_path / "r.sqlite")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("spg: error: --igtl-port: 70000 is not a TCP port")
    assert not (tmp_path / "r.sqlite").exists()


def test_bind_rule() -> None:
    assert check_bind("127.0.0.1", None, None) is False
    assert check_bind("::1", None, None) is False
    assert check_bind("localhost", None, None) is False
    with pytest.raises(InputError, match="only over TLS"):
        check_bind("192.168.1.20", None, None)
    with pytest.raises(InputError, match="both --tls-cert and --tls-key"):
        check_bind("192.168.1.20", Path("cert.pem"), None)


def test_bind_with_tls_files(tmp_path: Path) -> None:
    cert, key = tmp_path / "c.pem", tmp_path / "k.pem"
    with pytest.raises(InputError, match="no such file"):
        check_bind("0.0.0.0", cert, key)
    cert.write_text("x")
    key.write_text("x")
    assert check_bind("0.0.0.0", cert, key) is True


def test_users_add_from_stdin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    db = tmp_path / "records.sqlite"
    monkeypatch.setattr("sys.stdin", io.StringIO("a long password\n"))
    assert (
        main(
            ["users", "add", "phyllis", "--role", "physicist", "--password-stdin", "--db", str(db)]
        )
        == 0
    )
    with RecordStore.open(db) as store:
        user = store.console_user("phyllis")
        assert user is not None and user.role == "physicist" and user.active
        assert user.password_hash.startswith("$argon2id$")
        assert store.verify().ok


def test_users_add_refuses_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    db = tmp_path / "records.sqlite"
    assert (
        main(["users", "add", "x", "--role", "surgeon", "--password-stdin", "--db", str(db)]) == 2
    )
    assert "unknown role 'surgeon'" in capsys.readouterr().err
    monkeypatch.setattr("sys.stdin", io.StringIO("short\n"))
    assert main(["users", "add", "x", "--role", "admin", "--password-stdin", "--db", str(db)]) == 2
    assert "spg: error: password: a password needs at least 8 characters" in capsys.readouterr().err
