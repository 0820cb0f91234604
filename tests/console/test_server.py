"""The console's composition without a browser: the one-time setup token for the first admin,
and the records reconciled when the console starts again."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from spg.config import default_config
from spg.console.server import ConsoleServer, ConsoleSettings, Refused
from spg.store import MonitoringEnd, PermitState, RecordStore
from tests.store.conftest import calibrate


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
    # A console and its monitoring process killed mid-run left the run open, the permit on.
    with RecordStore.open(settings.database) as store:
        cals = [calibrate(store, f"cam{i}", str(i), np.random.default_rng(i)) for i in range(3)]
        mid = store.start_monitoring(calibration_ids=cals, targets=["1"], tolerance_mm=2.0)
        store.record_permit_change(state=PermitState.ON, reason="requested", monitoring_id=mid)
    again = ConsoleServer(default_config(), settings)  # users exist: no token is offered
    try:
        assert again.setup_token is None
        # Started again, the console reconciles the records as every spg stage does first.
        summary = again.store.monitoring(mid).summary
        assert summary is not None and summary.end is MonitoringEnd.ENDED_ABNORMALLY
        assert again.store.permit_changes()[-1].state is PermitState.OFF
        assert any("closed as ended abnormally" in e.text for e in again.treatment.events)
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
