"""The console through the browser (issue 10's acceptance tests): a full simulated treatment by a
therapist and a physicist, the refusals, and the beam held when the browser closes.

The tests of this module share one console (the treatment takes its stages in order); they run
in file order.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pyigtl
import pytest
from playwright.sync_api import Page, expect

from spg.cli import main
from tests.console.conftest import PASSWORD, Console

TIMEOUT_MS = 60_000
# A busy shared machine renders the simulated cameras slowly; nothing here waits on purpose.
expect.set_options(timeout=TIMEOUT_MS)


@pytest.fixture(scope="module")
def pages(console: Console, browser: Any) -> Iterator[dict[str, Page]]:
    out = {}
    contexts = []
    for who, size in (("terry", (1366, 768)), ("phyllis", (1920, 1080))):
        context = browser.new_context(viewport={"width": size[0], "height": size[1]})
        contexts.append(context)
        page = context.new_page()
        page.set_default_timeout(TIMEOUT_MS)
        page.goto(console.url + "/")
        page.get_by_label("User name", exact=True).fill(who)
        page.get_by_label("Password", exact=True).fill(PASSWORD)
        page.get_by_role("button", name="Log in").click()
        expect(page.get_by_text(f"{who} (")).to_be_visible()
        out[who] = page
    yield out
    for context in contexts:
        with contextlib.suppress(Exception):  # the last test closes every browser itself
            context.close()


def permit(page: Page) -> Any:
    return page.get_by_role("status", name="Beam permit")


def click(page: Page, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).click()


def actions(console: Console) -> list[tuple[str, str]]:
    return [(a.operator, a.action) for a in console.server.store.operator_actions()]


def position(page: Page, *, correct_one_name: bool = False) -> None:
    """Propose the naming (correcting one name by click), position, and confirm every chair move
    until the patient is aligned."""
    page.goto(page.url.split("#")[0] + "#positioning")
    expect(page.locator("#plan option")).to_have_count(1)
    click(page, "Propose naming")
    expect(page.locator("#positioning-state")).to_contain_text("automatic naming")
    if correct_one_name:
        target = page.locator("#naming-cameras figure[data-camera=cam1] circle.named").first
        label = target.get_attribute("aria-label") or ""
        unnamed_label, name = label.rsplit(" ", 1)
        target.click()
        click(page, "Clear name")
        detection = page.get_by_role("button", name=unnamed_label, exact=True)
        expect(detection).to_be_attached()
        detection.click()
        page.get_by_label("Reference target").select_option(name)
        click(page, "Name")
        expect(page.get_by_role("button", name=label, exact=True)).to_be_attached()
        expect(page.locator("#positioning-state")).to_contain_text("(edited)")
    click(page, "Position")
    state = page.locator("#positioning-state")
    move = page.get_by_role("button", name="Move chair", exact=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if move.is_visible():
            table = page.get_by_role("table", name="Proposed chair move")
            for column in ("Target", "Current", "Delta"):
                expect(table).to_contain_text(column)
            iec = page.get_by_role("table", name="IEC 61217 table-top correction")
            for term in ("lateral", "longitudinal", "vertical", "pitch", "roll", "rotation"):
                expect(iec).to_contain_text(term)
            move.click()
            expect(move).to_be_hidden()
        if "aligned" in (state.text_content() or ""):
            return
        page.wait_for_timeout(100)
    pytest.fail(f"positioning did not end aligned: {state.text_content()}")


class IGTLClient:
    """Reads the console's OpenIGTLink stream as 3D Slicer would; messages checked with
    pyigtl's header parser (as the command line's test)."""

    def __init__(self, port: int) -> None:
        self.conn = socket.create_connection(("127.0.0.1", port), timeout=5.0)
        self.conn.settimeout(0.2)
        self.data = bytearray()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        while not self.stop.is_set():
            try:
                chunk = self.conn.recv(65536)
            except TimeoutError:
                continue
            if not chunk:
                return
            self.data.extend(chunk)

    def messages(self) -> list[tuple[str, str, bytes]]:
        self.stop.set()
        self.thread.join(5.0)
        self.conn.close()
        data, out = bytes(self.data), []
        while len(data) >= 58:
            header = pyigtl.MessageBase.parse_header(data[:58])
            size = header["body_size"]
            if len(data) < 58 + size:
                break  # the stream was cut mid-message when the client stopped reading
            out.append((header["message_type"], header["device_name"], data[58 : 58 + size]))
            data = data[58 + size :]
        return out


def test_stage_out_of_order_is_refused_as_on_the_command_line(
    console: Console, pages: dict[str, Page], tmp_path: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    t = pages["terry"]
    t.goto(console.url + "/#system")
    click(t, "System check")
    message = t.get_by_role("alert")
    expect(message).to_contain_text("system check needs")
    assert main(["system-check", "--db", str(tmp_path / "fresh.sqlite")]) == 2
    cli = capsys.readouterr().err.strip().splitlines()[-1]  # after any progress line
    assert cli == f"spg: error: {message.text_content()}"
    assert ("terry", "system check: run: refused") in actions(console)


def test_full_simulated_treatment(console: Console, pages: dict[str, Page]) -> None:
    t, p = pages["terry"], pages["phyllis"]
    # Live views: every camera, with the threshold slider and the binary view.
    t.goto(console.url + "/#live")
    expect(t.locator("#live-cameras figure")).to_have_count(3)
    expect(t.get_by_role("slider", name="Threshold")).to_be_visible()
    expect(t.get_by_role("img", name="cam1 binary image")).to_be_visible()
    # Calibration by the therapist: the proposed identification drawn on the image.
    t.goto(console.url + "/#calibration")
    click(t, "Calibrate")
    expect(t.locator("#calibration-cameras circle.named").first).to_be_attached()
    named = t.locator("#calibration-cameras figure[data-camera=cam2] circle.named")
    assert named.count() >= 8
    click(t, "Compute calibration")
    results = t.get_by_role("table", name="Calibration results")
    expect(results).to_contain_text("accepted (id")
    expect(t.get_by_role("table", name="Calibration check")).to_contain_text("passed")
    # A therapist cannot accept a calibration …
    click(t, "Accept calibration")
    expect(t.get_by_role("alert")).to_contain_text("therapists lack it")
    # … a physicist does.
    p.goto(console.url + "/#calibration")
    click(p, "Accept calibration")
    expect(p.locator("#calibration-state")).to_have_text("calibrations accepted by a physicist")
    # System check.
    t.goto(console.url + "/#system")
    click(t, "System check")
    expect(t.locator("#system-state")).to_contain_text("passed")
    expect(t.get_by_role("table", name="System check targets")).to_contain_text("pass")
    # Positioning with one corrected name, every chair move confirmed by "Move chair".
    position(t, correct_one_name=True)
    expect(t.get_by_role("table", name="Positioning iterations")).to_contain_text("yes")
    # The positioning report gives the chair correction in IEC 61217 terms too.
    run_id = console.server.stages.positioned.run_id  # type: ignore[union-attr]
    assert "IEC lat, lng, vrt" in console.server.report("positioning", run_id)
    # Monitoring: the beam permit comes on; OpenIGTLink streams it (configured port).
    t.goto(console.url + "/#monitoring")
    expect(permit(t)).to_have_text("OFF")
    assert console.server.igtl is not None
    slicer = IGTLClient(console.server.igtl.port)
    click(t, "Start monitoring")
    expect(permit(t)).to_have_text("ON", timeout=20_000)
    expect(t.get_by_role("table", name="Target displacements")).to_contain_text("tumour")
    # The physicist moves the patient from the simulation panel: HELD within a second.
    p.goto(console.url + "/#simulation")
    click(p, "Move patient")
    moved = time.monotonic()
    expect(permit(t)).to_have_text("HELD", timeout=1_000)
    assert time.monotonic() - moved < 1.0
    expect(t.get_by_role("list", name="Event log")).to_contain_text("monitoring ended: movement")
    console.server.treatment.join(10.0)
    deadline = time.monotonic() + 5.0  # the server sends what the closed stream queued
    while b"OFF" not in slicer.data and time.monotonic() < deadline:
        time.sleep(0.05)
    messages = slicer.messages()
    permits = [body[4:].decode() for kind, name, body in messages if name == "PermitState"]
    poses = [body for kind, name, body in messages if name == "PatientToBeam"]
    assert "ON" in permits and permits[-1] == "OFF"  # the hold reached 3D Slicer
    assert poses and all(len(p) == 48 for p in poses)
    assert {kind for kind, _, _ in messages} >= {"STRING", "TRANSFORM"}
    # All of it in the records and the audit.
    t.goto(console.url + "/#records")
    click(t, "Verify audit")
    expect(t.get_by_role("status", name="Audit result")).to_contain_text("audit ok")
    expect(t.get_by_role("table", name="Monitoring runs")).to_contain_text("movement")
    expect(t.get_by_role("table", name="Positioning runs")).to_be_visible()
    done = actions(console)
    for entry in (
        ("terry", "console: login"),
        ("terry", "calibration: computed"),
        ("terry", "console: request refused"),
        ("phyllis", "calibration: accepted by physicist"),
        ("terry", "system check: run"),
        ("terry", "positioning: identification changed"),
        ("terry", "positioning: chair move confirmed"),
        ("terry", "monitoring: beam enable requested"),
        ("phyllis", "simulation: move_patient"),
    ):
        assert entry in done, entry
    record = console.server.store.monitoring(1)
    assert record.summary is not None and record.summary.end.value == "movement"
    assert console.server.store.verify().ok


def test_therapist_cannot_open_the_simulation_panel(
    console: Console, pages: dict[str, Page]
) -> None:
    t = pages["terry"]
    expect(t.get_by_role("link", name="Simulation")).to_be_hidden()
    t.goto(console.url + "/#simulation")
    expect(t.get_by_text("needs the physicist role")).to_be_visible()
    expect(t.get_by_role("button", name="Move patient")).to_be_hidden()
    csrf = t.evaluate("() => document.cookie")  # HttpOnly: the session cookie is not readable
    assert "spg_session" not in csrf


def _client(console: Console, name: str, password: str = PASSWORD) -> tuple[httpx.Client, str]:
    client = httpx.Client(base_url=console.url, timeout=30.0)
    r = client.post("/api/login", json={"name": name, "password": password})
    if r.status_code != 200:
        client.close()
        pytest.fail(r.text)
    return client, r.json()["csrf"]


def test_refusals_are_refused_and_audited(console: Console) -> None:
    therapist, csrf = _client(console, "terry")
    try:
        _refusals(console, therapist, csrf)
    finally:
        therapist.close()


def _refusals(console: Console, therapist: httpx.Client, csrf: str) -> None:
    r = therapist.post(
        "/api/simulation", json={"action": "move_patient"}, headers={"X-CSRF-Token": csrf}
    )
    assert r.status_code == 403 and "therapists lack it" in r.json()["detail"]
    # A POST without the CSRF token.
    before = len(actions(console))
    r = therapist.post("/api/monitoring/stop")
    assert r.status_code == 403 and "CSRF" in r.json()["detail"]
    assert actions(console)[before:] == [("terry", "console: request refused")]
    # A wrong password.
    r = httpx.post(console.url + "/api/login", json={"name": "terry", "password": "wrong one"})
    assert r.status_code == 401 and r.json()["detail"] == "wrong user name or password"
    assert actions(console)[-1] == ("terry", "console: failed login")
    # An expired session.
    console.clock.offset_s = 9 * 3600.0
    try:
        r = therapist.get("/api/session")
        assert r.status_code == 401 and "expired" in r.json()["detail"]
        assert actions(console)[-1] == ("terry", "console: session expired")
    finally:
        console.clock.offset_s = 0.0
    r = therapist.get("/api/session")
    assert r.status_code == 401  # an expired login stays ended
    # Failed logins are rate-limited.
    for _ in range(5):
        httpx.post(console.url + "/api/login", json={"name": "mallory", "password": "x" * 8})
    r = httpx.post(console.url + "/api/login", json={"name": "mallory", "password": "x" * 8})
    assert r.status_code == 429


def test_closing_the_browser_while_the_beam_is_on_holds_the_beam(
    console: Console, browser: Any
) -> None:
    context = browser.new_context(viewport={"width": 1366, "height": 768})
    page = context.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    page.goto(console.url + "/")
    page.get_by_label("User name", exact=True).fill("terry")
    page.get_by_label("Password", exact=True).fill(PASSWORD)
    click(page, "Log in")
    expect(page.get_by_text("terry (")).to_be_visible()
    position(page)
    page.goto(console.url + "/#monitoring")
    click(page, "Start monitoring")
    expect(permit(page)).to_have_text("ON", timeout=20_000)
    # The loop runs in its own process: killed (SIGKILL), the beam stays off, HELD with the
    # reason, and the record is closed as ended abnormally with the permit recorded off.
    treatment = console.server.treatment
    store = console.server.store
    process = treatment.process
    assert process is not None and process.process.pid != os.getpid()
    run_id = store.monitoring_runs()[-1].id
    os.kill(process.process.pid, signal.SIGKILL)
    expect(permit(page)).to_have_text("HELD")
    treatment.join(10.0)
    assert not treatment.running and treatment.permit().value == "HELD"
    expect(page.get_by_role("list", name="Event log")).to_contain_text("killed by SIGKILL")
    assert "watchdog opened the beam permit" in " ".join(e.text for e in treatment.events)
    record = store.monitoring(run_id)
    assert record.summary is not None and record.summary.end.value == "ended_abnormally"
    assert store.permit_changes()[-1].state.value == "off"
    # That run never ended, so the positioning stands: monitor again, then lose every browser.
    click(page, "Start monitoring")
    expect(permit(page)).to_have_text("ON", timeout=20_000)
    for other in browser.contexts:
        other.close()  # every console connection is lost
    treatment.join(10.0)
    assert not treatment.running
    assert treatment.permit().value == "HELD"
    assert treatment.summary is not None and treatment.summary.end.value == "operator_stop"
    assert (
        "spg console",
        "monitoring: stop pressed",
    ) in actions(console)
    last = console.server.store.operator_actions()[-1]
    assert "connection was lost" in str(last.detail) or any(
        "connection was lost" in str(a.detail) for a in console.server.store.operator_actions()
    )
    assert store.permit_changes()[-1].state.value == "off" and store.verify().ok
