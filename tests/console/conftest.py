"""Fixtures of the console tests: the console served by uvicorn in-process on a free loopback
port, its users, and Debian's Chromium driven by Playwright (no browser download)."""

from __future__ import annotations

import datetime as dt
import shutil
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pytest
import uvicorn

from spg.config import IGTLConfig, SimInterlockConfig, default_config
from spg.console.app import create_app
from spg.console.server import ConsoleServer, ConsoleSettings
from spg.console.users import Role

CHROMIUM = "/usr/bin/chromium"
PASSWORD = "correct horse battery"


@dataclass
class MovableClock:
    """Wall-clock time that a test can move forward (to expire a login)."""

    offset_s: float = 0.0

    def __call__(self) -> dt.datetime:
        return dt.datetime.now(dt.UTC) + dt.timedelta(seconds=self.offset_s)


@dataclass
class Console:
    """A served console."""

    url: str
    server: ConsoleServer
    clock: MovableClock
    extra: dict[str, Any] = field(default_factory=dict)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def serve(tmp: Path, **settings: Any) -> Iterator[Console]:
    """Serve a console on ``tmp`` until the generator is closed."""
    clock = MovableClock()
    # The permit's heartbeat allows for a test machine busy with other work (as the demo's tests).
    # The monitoring process at a nice value, not real time: it renders the simulated cameras too,
    # and at SCHED_FIFO it takes a whole core from the browsers these tests drive on a shared
    # machine (docs/BENCHMARKS.md, console run 3); without any priority a loaded machine starves
    # its grabs past the loop's deadline.  The tests check behaviour, not the loop's timing.
    base = default_config()
    config = replace(
        base,
        interlock=SimInterlockConfig(heartbeat_timeout_ms=2000.0, watchdog_ms=2000.0),
        monitoring=replace(base.monitoring, scheduling="nice"),
    )
    server = ConsoleServer(
        config,
        ConsoleSettings(
            database=tmp / "records.sqlite", calibration_dir=tmp / "calibrations", **settings
        ),
        clock=clock,
    )
    server.users.add_user("terry", Role.THERAPIST, PASSWORD, by="test")
    server.users.add_user("phyllis", Role.PHYSICIST, PASSWORD, by="test")
    port = _free_port()
    config = uvicorn.Config(
        create_app(server), host="127.0.0.1", port=port, log_level="warning", lifespan="off"
    )
    web = uvicorn.Server(config)
    thread = threading.Thread(target=web.run, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 20.0
    while not web.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    try:
        yield Console(f"http://127.0.0.1:{port}", server, clock)
    finally:
        web.should_exit = True
        thread.join(timeout=10.0)
        server.close()


@pytest.fixture(scope="module")
def console(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Console]:
    # OpenIGTLink while monitoring, as a room.toml with [igtl] asks (off unless configured).
    yield from serve(
        tmp_path_factory.mktemp("console"),
        disconnect_grace_s=0.3,
        igtl=IGTLConfig(port=_free_port()),
    )


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    if shutil.which(CHROMIUM) is None:
        pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium package (.ci/run does)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            yield b
        finally:
            b.close()
