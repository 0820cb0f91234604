"""The live views through the browser: a frozen, dropped or desynchronised camera shown in red,
gain and offset shown for a camera that supports them (and only then), and the QA screen with
the daily-QA gate (issue 10; issue 14 from the console).

The tests of this module share one fresh console (no calibration yet) and run in file order.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from playwright.sync_api import Page, expect

from spg.console.live import CameraView, LiveView, pack_live, unpack_live
from spg.workflow.monitoring.preview import Preview
from spg.workflow.qa_gate import qa_notice
from tests.console.conftest import PASSWORD, Console, serve

TIMEOUT_MS = 60_000
RED = "rgb(198, 40, 40)"  # console.css --held: the colour of HELD and of a faulty camera


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Console]:
    yield from serve(tmp_path_factory.mktemp("console-live"))


@pytest.fixture(scope="module")
def phyllis(fresh: Console, browser: Any) -> Iterator[Page]:
    context = browser.new_context(viewport={"width": 1366, "height": 768})
    page = context.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    login(page, fresh, "phyllis")
    yield page
    with contextlib.suppress(Exception):
        context.close()


def login(page: Page, console: Console, who: str) -> None:
    page.goto(console.url + "/")
    page.get_by_label("User name", exact=True).fill(who)
    page.get_by_label("Password", exact=True).fill(PASSWORD)
    page.get_by_role("button", name="Log in").click()
    expect(page.get_by_text(f"{who} (")).to_be_visible(timeout=TIMEOUT_MS)


def simulate(page: Page, console: Console, action: str, camera: str, grabs: int) -> None:
    page.goto(console.url + "/#simulation")
    page.get_by_label("Simulated camera").select_option(camera)
    page.get_by_label("Amount").fill(str(grabs))
    page.get_by_role("button", name=action, exact=True).click()
    expect(page.locator("#message")).to_contain_text(f"camera {camera}")


def test_frozen_and_dropped_cameras_are_shown_in_red(fresh: Console, phyllis: Page) -> None:
    page = phyllis
    page.goto(fresh.url + "/#live")
    cams = page.locator("#live-cameras figure")
    expect(cams).to_have_count(3, timeout=TIMEOUT_MS)
    healthy = page.locator("#live-cameras figure[data-camera=cam1]")
    expect(healthy).not_to_have_class("camera fault")
    # The JPEGs of the binary live message are decoded (off the main thread) and drawn: the
    # grey and the binary image, each a canvas of the downscaled size with its frame's number.
    page.wait_for_function(
        "() => { const c = [...document.querySelectorAll("
        "'#live-cameras figure[data-camera=cam1] canvas')]; return c.length === 2 && "
        "c.every((x) => x.width > 0 && x.width <= 512 && x.dataset.frame !== undefined); }",
        timeout=TIMEOUT_MS,
    )
    simulate(page, fresh, "Freeze camera", "cam2", 100_000)
    page.goto(fresh.url + "/#live")
    frozen = page.locator("#live-cameras figure[data-camera=cam2]")
    expect(frozen).to_have_class("camera fault", timeout=TIMEOUT_MS)
    text = frozen.locator(".fault-text")
    expect(text).to_contain_text("FAULT: camera cam2")
    expect(text).to_contain_text("repeats the image of frame")
    assert frozen.evaluate("e => getComputedStyle(e).borderTopColor") == RED
    assert text.evaluate("e => getComputedStyle(e).color") != "rgb(232, 234, 237)"  # not body text
    # Every camera of a faulty grab is framed; the text names the frozen one.
    simulate(page, fresh, "Drop camera", "cam3", 100_000)
    page.goto(fresh.url + "/#live")
    dropped = page.locator("#live-cameras figure[data-camera=cam3]")
    expect(dropped).to_have_class("camera fault", timeout=TIMEOUT_MS)
    expect(page.locator("#live-cameras")).to_contain_text("cam3", timeout=TIMEOUT_MS)
    expect(dropped.locator(".fault-text")).to_contain_text(
        "camera cam3 delivered no frame", timeout=TIMEOUT_MS
    )
    assert dropped.evaluate("e => getComputedStyle(e).borderTopColor") == RED
    # Cleared from the panel, the red goes away again.
    page.goto(fresh.url + "/#simulation")
    page.get_by_role("button", name="Clear", exact=True).click()
    expect(page.locator("#message")).to_contain_text("camera faults cleared")
    page.goto(fresh.url + "/#live")
    expect(healthy).not_to_have_class("camera fault", timeout=TIMEOUT_MS)
    expect(page.locator("#live-cameras figure.fault")).to_have_count(0, timeout=TIMEOUT_MS)
    # A desynchronised camera: the grab's cameras out of sync, in red.
    simulate(page, fresh, "Desynchronise camera", "cam1", 100_000)
    page.goto(fresh.url + "/#live")
    expect(healthy).to_have_class("camera fault", timeout=TIMEOUT_MS)
    expect(healthy.locator(".fault-text")).to_contain_text("out of sync")
    expect(healthy.locator(".fault-text")).to_contain_text("cam1")
    assert healthy.evaluate("e => getComputedStyle(e).borderTopColor") == RED
    page.goto(fresh.url + "/#simulation")
    page.get_by_role("button", name="Clear", exact=True).click()
    page.goto(fresh.url + "/#live")
    expect(page.locator("#live-cameras figure.fault")).to_have_count(0, timeout=TIMEOUT_MS)


def test_gain_and_offset_where_the_camera_supports_them(fresh: Console, phyllis: Page) -> None:
    page = phyllis
    page.goto(fresh.url + "/#live")
    page.locator("#threshold-camera").select_option("cam1")
    gain = page.get_by_role("spinbutton", name="Gain")
    expect(gain).to_be_visible(timeout=TIMEOUT_MS)
    expect(page.get_by_role("spinbutton", name="Offset")).to_be_visible()
    gain.fill("1.5")
    gain.dispatch_event("change")
    expect(gain).to_have_value("1.5")
    rig = fresh.server.rig
    wanted = (
        "phyllis",
        "live view: camera control set",
        {"camera": "cam1", "name": "gain", "value": 1.5},
    )

    def done() -> list[tuple[str, str, dict[str, object]]]:
        return [(a.operator, a.action, a.detail) for a in fresh.server.store.operator_actions()]

    # The server sets the control and then writes the audit entry: wait for both
    # (the rig's value can be seen before the audit row is committed).
    for _ in range(100):
        if wanted in done():
            break
        page.wait_for_timeout(50)
    assert {c.name: c.value for c in rig.controls("cam1")} == {"gain": 1.5, "offset": 0.0}
    assert wanted in done()
    # A camera without controls shows none.
    original = rig.controls
    rig.controls = lambda camera: ()  # type: ignore[method-assign]
    try:
        expect(gain).to_have_count(0, timeout=TIMEOUT_MS)
    finally:
        rig.controls = original  # type: ignore[method-assign]
    rig.set_control("cam1", "gain", 1.0)


def test_the_qa_screen_and_the_daily_qa_gate(fresh: Console, phyllis: Page) -> None:
    page = phyllis
    page.goto(fresh.url + "/#qa")
    banner = page.get_by_role("alert", name="Daily QA")
    expect(banner).to_be_hidden()
    # Before any calibration the daily QA fails; the banner says what spg says before a stage.
    page.get_by_role("button", name="Run daily QA").click()
    expect(page.get_by_role("table", name="QA results")).to_contain_text(
        "calibration-rmse", timeout=TIMEOUT_MS
    )
    expect(page.get_by_role("table", name="QA results")).to_contain_text("FAIL")
    notice = qa_notice(fresh.server.store)
    assert notice is not None and "daily QA run 1" in notice
    expect(banner).to_have_text(f"warning: {notice}")
    page.goto(fresh.url + "/#system")
    expect(banner).to_be_visible()  # on every screen, at the start of every stage
    run = fresh.server.store.latest_qa_run("daily")
    assert run is not None and run.operator == "phyllis" and not run.passed
    # The trend of a test over its runs.
    page.goto(fresh.url + "/#qa")
    page.get_by_label("QA test").select_option("calibration-rmse")
    page.get_by_role("button", name="Show trend").click()
    expect(page.get_by_role("table", name="QA trend")).to_contain_text("FAIL")
    # A therapist may not run QA or acknowledge it.
    client = httpx.Client(base_url=fresh.url, timeout=60.0)
    try:
        r = client.post("/api/login", json={"name": "terry", "password": PASSWORD})
        csrf = {"X-CSRF-Token": r.json()["csrf"]}
        r = client.post("/api/qa/run", json={"frequency": "daily"}, headers=csrf)
        assert r.status_code == 403 and "therapists lack it" in r.json()["detail"]
        r = client.post("/api/qa/acknowledge", json={"run": 1, "reason": "x"}, headers=csrf)
        assert r.status_code == 403
        # In a configured room the patient stages are refused with the workflow's message.
        fresh.server.ctx.qa_required = True
        try:
            r = client.post("/api/monitoring/start", headers=csrf)
            assert r.status_code == 409
            assert r.json()["detail"] == f"monitoring refused: {notice}"
            # A physicist acknowledges with a reason: the gate opens, the banner goes.
            page.get_by_label("Reason").fill("phantom not set up: no calibration yet")
            page.get_by_role("button", name="Acknowledge").click()
            expect(page.get_by_role("table", name="QA runs")).to_contain_text(
                "phyllis: phantom not set up"
            )
            expect(banner).to_be_hidden()
            r = client.post("/api/monitoring/start", headers=csrf)
            assert r.status_code == 409 and "refused: daily QA" not in r.json()["detail"]
        finally:
            fresh.server.ctx.qa_required = False
    finally:
        client.close()
    acks = fresh.server.store.qa_acknowledgements(1)
    assert [(a.physicist, a.reason) for a in acks] == [
        ("phyllis", "phantom not set up: no calibration yet")
    ]
    r = httpx.get(fresh.url + "/api/qa/reports/1")
    assert r.status_code == 401  # the report needs a login


def test_live_images_go_only_to_a_page_that_shows_them(fresh: Console) -> None:
    # A page on a screen without cameras (monitoring, records; or hidden) gets the states but
    # no live image: the console makes and sends them only while some page says it shows them.
    from websockets.sync.client import connect

    with httpx.Client(base_url=fresh.url) as client:
        client.post("/api/login", json={"name": "terry", "password": PASSWORD}).raise_for_status()
        cookie = f"spg_session={client.cookies['spg_session']}"
    treatment = fresh.server.treatment
    before = treatment.viewers
    url = "ws://" + fresh.url.split("://", 1)[1] + "/ws"
    with connect(url, additional_headers={"Cookie": cookie}, max_size=None) as ws:
        first = ws.recv(timeout=20)
        assert isinstance(first, str) and json.loads(first)["type"] == "status"
        until = time.monotonic() + 1.0
        while (left := until - time.monotonic()) > 0:
            with contextlib.suppress(TimeoutError):
                assert isinstance(ws.recv(timeout=left), str)  # states only, no image
        assert treatment.viewers == before
        ws.send("images on")
        until = time.monotonic() + 30.0
        data: str | bytes = ""
        while isinstance(data, str):
            data = ws.recv(timeout=max(0.0, until - time.monotonic()))
        message, images = unpack_live(data)
        assert message["type"] == "live" and len(images) == 2 * len(message["cameras"]) == 6
        assert treatment.viewers == before + 1
        ws.send("images off")
        until = time.monotonic() + 10.0
        while treatment.viewers != before and time.monotonic() < until:
            with contextlib.suppress(TimeoutError):
                ws.recv(timeout=0.05)
        assert treatment.viewers == before
    until = time.monotonic() + 10.0  # the connection's end counts too (nothing left on)
    while treatment.viewers != before and time.monotonic() < until:
        time.sleep(0.05)
    assert treatment.viewers == before


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=64), st.binary(max_size=64)), max_size=3))
def test_a_live_frame_round_trips_and_a_short_one_is_refused(jpegs: list[Any]) -> None:
    cameras = [
        {"name": f"cam{i}", "image_bytes": len(a), "binary_bytes": len(b)}
        for i, (a, b) in enumerate(jpegs, 1)
    ]
    images = [x for pair in jpegs for x in pair]
    message = {"type": "live", "cameras": cameras, "faults": {}}
    data = pack_live(message, images)
    assert unpack_live(data) == (message, images)
    if images and any(images):
        with pytest.raises(ValueError, match="short of camera"):
            unpack_live(data[:-1])
    with pytest.raises(ValueError, match="after its images"):
        unpack_live(data + b"x")
    with pytest.raises(ValueError, match="shorter than its header"):
        unpack_live(data[:5])


def test_images_made_elsewhere_are_encoded_at_once_not_at_the_next_tick() -> None:
    # The monitoring process sends its previews at the view's rate; a view on its own clock of
    # the same rate beat with it (a tick just before an image found nothing new), so 10 Hz
    # images reached the page at 6-7 Hz.  Woken by each, the view encodes it at once.
    rng = np.random.default_rng(3)
    box: list[tuple[tuple[Preview, ...], float]] = []

    def make(n: int) -> None:
        image = rng.integers(0, 255, (48, 64), dtype=np.uint8)
        box.append(((Preview("cam1", n, image, (64, 48)),), time.time()))

    view = LiveView(
        grab=lambda: None,
        latest=lambda: box[-1] if box else None,
        views=lambda camera: CameraView(None, [], [], []),
        watching=lambda: True,
        searching=lambda: False,
        rate_hz=0.2,  # a tick every 5 s: only a wake can be this quick
    )
    view.start()
    try:
        time.sleep(0.2)  # the first tick, at the start: nothing to show yet
        assert view.slot.get()[0] == 0
        for n in range(1, 4):
            before = view.slot.get()[0]
            make(n)
            began = time.monotonic()
            view.wake.set()
            while view.slot.get()[0] == before and time.monotonic() - began < 2.0:
                time.sleep(0.005)
            assert time.monotonic() - began < 1.0
            _, data = view.slot.get()
            message, _ = unpack_live(data)
            assert [c["frame"] for c in message["cameras"]] == [n]
    finally:
        view.close()
