"""Benchmark of the operator console (issue 10): frame-to-browser latency and the monitoring
loop's per-frame time with browsers attached.

The console is served by uvicorn in-process on the simulated room; the stages are taken through
its HTTP API (calibrate, accept, system check, position with every chair move confirmed).  Then,
in the same run, three monitoring runs of ``--beam-on`` seconds of (simulated) beam each: with no
browser, with one and with three Chromium pages (Playwright, Debian's ``/usr/bin/chromium``)
logged in on the monitoring screen.  Printed:

* the loop's per-frame processing time, p50 and p99, per run, and the ratio of p99 with one and
  three browsers against none (goal ≤ 1.10; there is no independent peer for this figure, so the
  reference is the same loop without browsers, measured in the same run);
* the latency from a frame's capture (the wall-clock arrival of the grab) to the browser's
  handling of its live image and of its monitoring state (the beam-permit status), p50 and p99,
  measured in the browser (goal ≤ 100 ms p99 for the permit state).

The permit's heartbeat timeout is raised to 2 s (as in the demo's tests) so that a busy shared
machine does not end a run by a late heartbeat.

    uv run --frozen python benchmarks/bench_console.py [--beam-on 4] [--json]
"""

from __future__ import annotations

import argparse
import json
import platform
import socket
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import uvicorn

from spg.config import SimInterlockConfig, default_config
from spg.console.app import create_app
from spg.console.server import ConsoleServer, ConsoleSettings
from spg.console.users import Role

PASSWORD = "benchmark password"


def _serve(tmp: Path, beam_on_s: float) -> tuple[ConsoleServer, uvicorn.Server, str]:
    config = replace(
        default_config(),
        interlock=SimInterlockConfig(heartbeat_timeout_ms=2000.0, watchdog_ms=2000.0),
    )
    server = ConsoleServer(
        config,
        ConsoleSettings(
            database=tmp / "records.sqlite", calibration_dir=tmp / "cal", beam_on_s=beam_on_s
        ),
    )
    server.users.add_user("bench", Role.PHYSICIST, PASSWORD, by="benchmark")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    web = uvicorn.Server(
        uvicorn.Config(
            create_app(server), host="127.0.0.1", port=port, log_level="warning", lifespan="off"
        )
    )
    threading.Thread(target=web.run, daemon=True).start()
    while not web.started:
        time.sleep(0.02)
    return server, web, f"http://127.0.0.1:{port}"


def _prepare(client: httpx.Client) -> None:
    r = client.post("/api/login", json={"name": "bench", "password": PASSWORD})
    r.raise_for_status()
    client.headers["X-CSRF-Token"] = r.json()["csrf"]
    for path in ("/api/calibration/capture", "/api/calibration/compute", "/api/calibration/accept"):
        client.post(path).raise_for_status()
    client.post("/api/system-check").raise_for_status()
    _position(client)


def _position(client: httpx.Client) -> None:
    plan = client.get("/api/positioning").json()["plans"][0]["key"]
    client.post("/api/positioning/plan", json={"plan": plan}).raise_for_status()
    client.post("/api/positioning/start", json={}).raise_for_status()
    while True:
        p = client.get("/api/positioning").json()
        if p["pending_move"]:
            client.post("/api/positioning/move", json={"confirm": True}).raise_for_status()
        elif not p["running"]:
            break
        time.sleep(0.05)
    if not (p["result"] and p["result"]["aligned"]):
        raise SystemExit(f"positioning failed: {p['result'] or p['error']}")


def _monitor(client: httpx.Client, server: ConsoleServer) -> dict[str, Any]:
    client.post("/api/monitoring/start").raise_for_status()
    time.sleep(0.2)
    server.treatment.join()
    s = server.treatment.summary
    if s is None or s.end.value != "dose_complete":
        raise SystemExit(f"monitoring did not complete: {None if s is None else s.reason}")
    t = s.trace.processing_ms
    return {
        "frames": len(t),
        "p50_ms": float(np.percentile(t, 50)),
        "p99_ms": float(np.percentile(t, 99)),
        "fps": float(len(t) / max(1e-9, float(s.trace.timestamp_s[-1] - s.trace.timestamp_s[0])))
        if len(t) > 1
        else 0.0,
    }


def _percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0}
    a = np.asarray(values, dtype=float)
    q25, q50, q75, q99 = np.percentile(a, [25, 50, 75, 99])
    return {
        "n": int(a.size),
        "p50_ms": float(q50),
        "iqr_ms": float(q75 - q25),
        "p99_ms": float(q99),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--beam-on", type=float, default=4.0, help="simulated seconds of beam")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        server, web, url = _serve(Path(tmp), args.beam_on)
        results: dict[str, Any] = {"machine": platform.platform(), "beam_on_s": args.beam_on}
        try:
            with httpx.Client(base_url=url, timeout=300.0) as client, sync_playwright() as p:
                _prepare(client)
                runs = {"none": _monitor(client, server)}
                browser = p.chromium.launch(
                    executable_path="/usr/bin/chromium", args=["--no-sandbox"]
                )
                pages = []
                for n in (1, 3):
                    while len(pages) < n:
                        page = browser.new_context().new_page()
                        page.goto(url + "/")
                        page.get_by_label("User name", exact=True).fill("bench")
                        page.get_by_label("Password", exact=True).fill(PASSWORD)
                        page.get_by_role("button", name="Log in").click()
                        page.get_by_text("bench (").wait_for()
                        page.goto(url + "/#monitoring")
                        pages.append(page)
                    time.sleep(1.0)
                    for page in pages:
                        page.evaluate("() => { spgLatency.live = []; spgLatency.status = []; }")
                    runs[f"{n}_browser"] = _monitor(client, server)
                    lat = pages[0].evaluate("() => spgLatency")
                    runs[f"{n}_browser"]["live_latency"] = _percentiles(lat["live"])
                    runs[f"{n}_browser"]["permit_latency"] = _percentiles(lat["status"])
                browser.close()
            none = runs["none"]["p99_ms"]
            for key in ("1_browser", "3_browser"):
                runs[key]["p99_ratio_vs_none"] = runs[key]["p99_ms"] / none
            results["runs"] = runs
        finally:
            web.should_exit = True
            server.close()
    if args.json:
        print(json.dumps(results, indent=2))
        return
    print(f"console benchmark, {args.beam_on:g} s of simulated beam per run — {results['machine']}")
    for key, r in results["runs"].items():
        line = (
            f"{key:>10}: {r['frames']:5d} frames ({r['fps']:.1f} frames/s of capture time), loop "
            f"p50 {r['p50_ms']:.3f} ms, p99 {r['p99_ms']:.3f} ms"
        )
        if "p99_ratio_vs_none" in r:
            line += f", p99 ÷ none {r['p99_ratio_vs_none']:.2f} (goal ≤ 1.10)"
        print(line)
        for name in ("live_latency", "permit_latency"):
            if name in r:
                q = r[name]
                if q["n"]:
                    print(
                        f"{'':12}{name.replace('_', ' ')}: p50 {q['p50_ms']:.1f} ms, IQR "
                        f"{q['iqr_ms']:.1f} ms, p99 {q['p99_ms']:.1f} ms ({q['n']} samples)"
                    )


if __name__ == "__main__":
    main()
