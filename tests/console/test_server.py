"""The console's composition without a browser: the one-time setup token for the first admin."""

from __future__ import annotations

from pathlib import Path

import pytest

from spg.config import default_config
from spg.console.server import ConsoleServer, ConsoleSettings, Refused


def test_first_admin_by_the_setup_token(tmp_path: Path) -> None:
    settings = ConsoleSettings(database=tmp_path / "r.sqlite", calibration_dir=tmp_path / "cal")
    server = ConsoleServer(default_config(), settings)
    try:
        token = server.setup_token
        assert token is not None and len(token) >= 16
        with pytest.raises(Refused, match="wrong setup token"):
            server.create_first_admin("guess", "root", "long enough")
        server.create_first_admin(token, "root", "long enough")
        assert server.setup_token is None
        with pytest.raises(Refused, match="already has users"):
            server.create_first_admin(token, "again", "long enough")
        _, viewer = server.users.login("root", "long enough", "127.0.0.1")
        assert viewer.role.value == "admin"
        done = [(a.operator, a.action) for a in server.store.operator_actions()]
        assert ("root", "console: failed setup") in done
        assert ("root", "console: first admin created") in done
    finally:
        server.close()
    again = ConsoleServer(default_config(), settings)  # users exist: no token is offered
    try:
        assert again.setup_token is None
    finally:
        again.close()


def test_a_taken_openigtlink_port_is_refused_clearly(tmp_path: Path) -> None:
    import socket

    from spg.config import IGTLConfig
    from spg.errors import DeviceFault

    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        settings = ConsoleSettings(
            database=tmp_path / "r.sqlite", calibration_dir=tmp_path / "cal", igtl=IGTLConfig(port)
        )
        with pytest.raises(DeviceFault, match=f"OpenIGTLink: cannot listen on 127.0.0.1:{port}"):
            ConsoleServer(default_config(), settings)
