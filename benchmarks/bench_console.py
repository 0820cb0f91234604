"""Benchmark of the operator console (issue 10): frame-to-browser latency and the monitoring
loop's per-frame time with 0, 1 and 3 browsers attached, in the same run.

The console is served by uvicorn in-process on the simulated room; the stages are taken through
its HTTP API (calibrate, accept, system check, position with every chair move confirmed).  Three
Chromium pages (Playwright, Debian's ``/usr/bin/chromium``) are logged in; a condition with *k*
browsers has *k* of them open (WebSocket open) and the others on ``about:blank`` (WebSocket
closed; the console counts the connections before the run starts): with one browser it shows the
monitoring screen, with three the first two show the monitoring screen and the third the live
views (a room's screen of camera images; the console sends live images only to a page that shows
them).
A fourth condition is a diagnostic: no browser, but one WebSocket reader in its own process (the
console's whole server-side work for one connection — live images encoded and sent, the state
sent — without a browser renderer's processor load on the same machine).  After one discarded
warm-up run, ``--rounds`` rounds each run the four conditions once, in an order rotated from
round to round, ``--beam-on`` seconds of (simulated) beam per run.

The monitoring loop runs in its own process (docs/CONSOLE.md, "Monitoring in its own process");
its per-frame times are the run's summary, which that process hands back at the end of the run.

Printed, with the median over the rounds and the spread (min-max):

* the loop's per-frame processing time, p50 and p99 per run, and the ratio of p99 with one and
  three browsers against none **of the same round** (goal ≤ 1.10).  The reference is the same
  loop without browsers, measured beside it: there is no independent peer for this figure;
* the latency from a frame's capture (the wall-clock time its grab arrived in SPG, in the
  monitoring process) to the browser's handling of the monitoring state of that frame (the beam
  permit, ``Date.now()`` in the page), p50 and p99 over every browser run of the first page
  (goal ≤ 100 ms p99), and the same for the live image on the live-views page;
* where that latency goes, hop by hop (each stamped with the wall clock on its way: the loop's
  decision in the monitoring process, its reporter thread's send, the console's pipe reader,
  the WebSocket push, the page's handling), p50 and p99 of each, and the mean of each hop over
  the slowest 1 % of states: where the tail comes from;
* the permit latency with one and with three browsers apart, the first page's long tasks
  (Chrome's PerformanceObserver ``longtask``: main thread busy > 50 ms, wall time) and how many
  of the slowest push → browser states waited on one, and per condition the share of the
  machine's processor (all cores = 1) that the monitoring process, the Chromium renderers and
  the whole machine took: a page with much work shows a large renderer share, a starved one long
  tasks with a small share.

Why last session's ratio was contradictory (0.40-1.46): one run per condition, always in the
order none → one → three, the first one straight after positioning, and a p99 over 401 frames —
the fourth-worst frame, which a single disturbance of a shared machine sets.  Rounds in rotated
order, a discarded warm-up and the per-round ratio remove the order and drift; the spread shows
what is left.

    uv run --frozen python benchmarks/bench_console.py [--beam-on 3] [--rounds 3]
        [--scheduling fifo|rr|nice|none] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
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

#: The hops of a monitoring state's way to the browser (console.js ``spgLatency.hops``).
HOPS = (
    "capture → loop decision",
    "decision → reporter sent",
    "sent → console received",
    "received → WebSocket push",
    "push → browser handled",
)


def _serve(
    tmp: Path, beam_on_s: float, scheduling: str | None, cpus: tuple[int, ...] | None
) -> tuple[ConsoleServer, uvicorn.Server, str]:
    config = replace(
        default_config(),
        interlock=SimInterlockConfig(heartbeat_timeout_ms=2000.0, watchdog_ms=2000.0),
    )
    if scheduling is not None:  # room.toml's [monitoring] scheduling for the loop's process
        config = replace(config, monitoring=replace(config.monitoring, scheduling=scheduling))
    if cpus is not None:  # room.toml's [monitoring] cpus: the loop's CPU affinity
        config = replace(config, monitoring=replace(config.monitoring, cpus=cpus))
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


#: Chrome's long tasks (main thread busy > 50 ms), recorded in the page: [start wall ms, ms].
_LONGTASKS = """() => { window.spgLong = [];
  new PerformanceObserver((l) => { for (const e of l.getEntries())
    spgLong.push([performance.timeOrigin + e.startTime, e.duration]); })
  .observe({ type: "longtask", buffered: true }); }"""

_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    """Processor seconds (user + system) of a process, 0 when it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) * _TICK_S


def _renderers() -> list[int]:
    """The pids of Chromium's renderer processes."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if b"--type=renderer" in (d / "cmdline").read_bytes():
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids


def _machine_busy_s() -> float:
    """Processor seconds the whole machine spent busy (every core; /proc/stat)."""
    f = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (sum(f) - f[3] - f[4]) * _TICK_S  # all but idle and iowait


class _CpuShare:
    """The share of the machine's processor (all cores = 1) that the monitoring process, the
    browsers' renderers and the whole machine took during a run, sampled every 50 ms (the
    monitoring process's counters are gone once it exits)."""

    def __init__(self, server: ConsoleServer) -> None:
        self._server = server
        self._stop = threading.Event()
        self.monitor_s = 0.0
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> _CpuShare:
        self._began = time.monotonic()
        self._renderer_pids = _renderers()
        self._renderer0 = sum(_cpu_s(p) for p in self._renderer_pids)
        self._busy0 = _machine_busy_s()
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(0.05):
            mp = self._server.treatment.process
            if mp is not None and mp.process.pid is not None:
                self.monitor_s = max(self.monitor_s, _cpu_s(mp.process.pid))

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        wall = (time.monotonic() - self._began) * (os.cpu_count() or 1)
        self.shares = {
            "monitoring_process": self.monitor_s / wall,
            "renderers": (sum(_cpu_s(p) for p in self._renderer_pids) - self._renderer0) / wall,
            "machine": (_machine_busy_s() - self._busy0) / wall,
        }


def _monitor(client: httpx.Client, server: ConsoleServer, lost: list[str]) -> dict[str, Any]:
    """One monitoring run to the end of its dose.  A run that a loaded machine ends early (a
    hold: a late frame, a hung grab) is counted in ``lost``, the patient positioned again and the
    run repeated (at most three times)."""
    for _ in range(3):
        with _CpuShare(server) as cpu:
            client.post("/api/monitoring/start").raise_for_status()
            time.sleep(0.2)
            server.treatment.join()
        s = server.treatment.summary
        if s is not None and s.end.value == "dose_complete":
            break
        lost.append("not started" if s is None else f"{s.end.value}: {s.reason}")
        _position(client)
    else:
        raise SystemExit(f"monitoring did not complete three times: {lost[-3:]}")
    t = np.asarray(s.trace.processing_ms, dtype=float)
    span = float(s.trace.timestamp_s[-1] - s.trace.timestamp_s[0]) if len(t) > 1 else 0.0
    return {
        "frames": int(t.size),
        "p50_ms": float(np.percentile(t, 50)),
        "p99_ms": float(np.percentile(t, 99)),
        "fps": float(t.size / span) if span > 0 else 0.0,
        "processing_ms": t,
        "cpu_share": cpu.shares,
        "loop_cpus": s.realtime.get("cpus"),  # as granted to the loop's threads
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


def _spread(values: list[float]) -> dict[str, float]:
    return {
        "median": float(np.median(values)),
        "min": float(np.min(values)),
        "max": float(np.max(values)),
    }


#: A WebSocket reader without a browser, in its own process: the console's server-side work for
#: one connection without a renderer's processor load (the "reader" diagnostic condition).
_READER = """
import sys
from websockets.sync.client import connect
with connect(sys.argv[1], additional_headers={"Cookie": sys.argv[2]}, max_size=None) as ws:
    ws.send("images on")  # as a page showing the live views says
    for message in ws:  # acknowledged as the console's page does, after "drawing" it
        if isinstance(message, bytes):  # a live message is binary (spg.console.live.pack_live)
            ws.send("live-ack")
"""


def _attach(
    pages: list[Any],
    url: str,
    k: int,
    server: ConsoleServer,
    reader: list[subprocess.Popen[bytes]],
    cookie: str,
) -> None:
    """Put ``k`` pages on the console and the others on about:blank; ``k == -1``: no page but
    one WebSocket reader process.  With three pages the third shows the live views (the
    cameras: a room's third screen), the others the monitoring screen; with one, it shows the
    monitoring screen (no camera images are sent to it)."""
    if k != -1 and reader:
        reader.pop().terminate()
    if k == -1 and not reader:
        ws = "ws://" + url.split("://", 1)[1] + "/ws"
        reader.append(subprocess.Popen([sys.executable, "-c", _READER, ws, cookie]))
    for i, page in enumerate(pages):
        screen = "#live" if i == 2 else "#monitoring"
        if i < k and page.url != url + "/" + screen:
            page.goto(url + "/" + screen)
            page.get_by_text("bench (").wait_for()
            page.evaluate(_LONGTASKS)
        elif i >= k and page.url.startswith(url):
            page.goto("about:blank")
    deadline = time.monotonic() + 30.0
    while server.treatment.connections != abs(k):
        if time.monotonic() > deadline:
            raise SystemExit(f"{server.treatment.connections} connections, {k} expected")
        time.sleep(0.05)
    time.sleep(0.5)  # the first live messages of a fresh page are sent before the run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--beam-on", type=float, default=3.0, help="simulated seconds of beam")
    parser.add_argument("--rounds", type=int, default=3, help="rounds of the four conditions")
    parser.add_argument(
        "--scheduling",
        choices=("fifo", "rr", "nice", "none"),
        help="the monitoring process's scheduling (default: the room's, fifo)",
    )
    parser.add_argument(
        "--cpus",
        help="the loop's CPUs, comma-separated (room.toml [monitoring] cpus; default: the room's)",
    )
    parser.add_argument(
        "--conditions",
        default="0,-1,1,3",
        help="browsers per condition, comma-separated (-1: one WebSocket reader, no browser); "
        "0 is always run, the reference of every ratio",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    try:
        chosen = tuple(int(c) for c in args.conditions.split(","))
        cpus = None if args.cpus is None else tuple(int(c) for c in args.cpus.split(",") if c)
    except ValueError as exc:
        parser.error(f"--conditions and --cpus take comma-separated integers: {exc}")
    if not set(chosen) <= {0, -1, 1, 3}:
        parser.error(f"--conditions: each must be 0, -1, 1 or 3, got {args.conditions}")
    from playwright.sync_api import sync_playwright

    began = time.perf_counter()
    # browsers; -1: one WebSocket reader process, no browser
    conditions = (0, *(k for k in (-1, 1, 3) if k in chosen))
    reader: list[subprocess.Popen[bytes]] = []
    lost: list[str] = []
    runs: list[dict[str, Any]] = []
    latency: dict[str, list[float]] = {"permit": [], "live": [], "permit 1": [], "permit 3": []}
    live_hz: list[float] = []  # live messages a second on the live-views page, per run
    hops: list[list[float]] = []
    longtasks: list[list[float]] = []  # [start wall ms, duration ms] of the first page
    with tempfile.TemporaryDirectory() as tmp:
        server, web, url = _serve(Path(tmp), args.beam_on, args.scheduling, cpus)
        results: dict[str, Any] = {
            "machine": platform.platform(),
            "scheduling": server.config.monitoring.scheduling,
            "cpus": list(server.config.monitoring.cpus),
            "beam_on_s": args.beam_on,
            "rounds": args.rounds,
            "load_average_start": [round(v, 2) for v in os.getloadavg()],
        }
        try:
            with httpx.Client(base_url=url, timeout=300.0) as client, sync_playwright() as p:
                _prepare(client)
                cookie = f"spg_session={client.cookies['spg_session']}"
                browser = p.chromium.launch(
                    executable_path="/usr/bin/chromium", args=["--no-sandbox"]
                )
                pages = []
                for _ in range(3):
                    page = browser.new_context().new_page()
                    page.goto(url + "/")
                    page.get_by_label("User name", exact=True).fill("bench")
                    page.get_by_label("Password", exact=True).fill(PASSWORD)
                    page.get_by_role("button", name="Log in").click()
                    page.get_by_text("bench (").wait_for()
                    pages.append(page)
                _attach(pages, url, 0, server, reader, cookie)
                _monitor(client, server, lost)  # warm-up, discarded
                for r in range(args.rounds):
                    n = len(conditions)
                    order = conditions[r % n :] + conditions[: r % n]
                    for k in order:
                        _attach(pages, url, k, server, reader, cookie)
                        for page in pages[: max(k, 0)]:
                            page.evaluate(
                                "() => { spgLatency.live = []; spgLatency.liveAt = []; "
                                "spgLatency.status = []; spgLatency.hops = []; spgLong = []; }"
                            )
                        run = _monitor(client, server, lost) | {"round": r, "browsers": k}
                        if k > 0:
                            lat = pages[0].evaluate("() => spgLatency")
                            latency["permit"] += lat["status"]
                            latency[f"permit {k}"] += lat["status"]
                            if k == 3:  # the page showing the live views
                                latency["live"] += pages[2].evaluate("() => spgLatency.live")
                                # One message carries every camera's image; the rate while
                                # images flow (gaps over 1 s: the run's start and end).
                                at = np.diff(pages[2].evaluate("() => spgLatency.liveAt"))
                                flowing = at[at <= 1000.0]
                                if flowing.size:
                                    live_hz.append(1e3 * flowing.size / float(flowing.sum()))
                            hops += lat["hops"]
                            longtasks += pages[0].evaluate("() => spgLong")
                        runs.append(run)
                _attach(pages, url, 0, server, reader, cookie)
                browser.close()
        finally:
            for process in reader:
                process.terminate()
            web.should_exit = True
            server.close()
    summary: dict[str, Any] = {}
    for k in conditions:
        mine = [x for x in runs if x["browsers"] == k]
        pooled = np.concatenate([x["processing_ms"] for x in mine])
        summary[str(k)] = {
            "frames": int(pooled.size),
            "p50_ms": _spread([x["p50_ms"] for x in mine]),
            "p99_ms": _spread([x["p99_ms"] for x in mine]),
            "pooled_p99_ms": float(np.percentile(pooled, 99)),
            "fps": float(np.median([x["fps"] for x in mine])),
        }
        if k:
            ratios = []
            for r in range(args.rounds):
                none = next(x for x in runs if x["round"] == r and x["browsers"] == 0)
                this = next(x for x in runs if x["round"] == r and x["browsers"] == k)
                ratios.append(this["p99_ms"] / none["p99_ms"])
            summary[str(k)]["p99_ratio_vs_none"] = _spread(ratios)
        summary[str(k)]["cpu_share"] = {
            name: _spread([x["cpu_share"][name] for x in mine])
            for name in ("monitoring_process", "renderers", "machine")
        }
    results["conditions"] = summary
    results["permit_latency"] = _percentiles(latency["permit"])
    results["permit_latency_1_browser"] = _percentiles(latency["permit 1"])
    results["permit_latency_3_browsers"] = _percentiles(latency["permit 3"])
    results["live_latency"] = _percentiles(latency["live"])
    results["live_rate_hz"] = _spread(live_hz) if live_hz else None
    lt = np.asarray(longtasks, dtype=float).reshape(-1, 2)
    results["longtasks"] = {"count": len(lt)} | (
        {
            "p50_ms": float(np.median(lt[:, 1])),
            "max_ms": float(lt[:, 1].max()),
            "total_s": float(lt[:, 1].sum() / 1e3),
        }
        if len(lt)
        else {}
    )
    pushed = np.asarray(hops, dtype=float).reshape(-1, len(HOPS) + 1)
    h = pushed[:, : len(HOPS)]
    results["permit_hops"] = {name: _percentiles(list(h[:, i])) for i, name in enumerate(HOPS)}
    if len(h):  # which hop the slowest states (the total's top 1 %) spent their time in
        slow = h[h.sum(axis=1) >= np.percentile(h.sum(axis=1), 99)]
        results["permit_hops_of_slowest_1pct_ms"] = dict(
            zip(HOPS, (float(v) for v in slow.mean(axis=0)), strict=True)
        )
        # Of the slowest 1 % in push → browser (every state and long task is the first page's),
        # how many waited while that page's main thread ran a long task.
        tail = pushed[pushed[:, 4] >= np.percentile(pushed[:, 4], 99)]
        at, handled = tail[:, 5], tail[:, 5] + tail[:, 4]
        overlap = [
            bool(np.any((lt[:, 0] < e) & (lt[:, 0] + lt[:, 1] > a))) if len(lt) else False
            for a, e in zip(at, handled, strict=True)
        ]
        results["push_tail_during_longtask"] = {"states": len(tail), "in_longtask": sum(overlap)}
    granted = sorted({str(x["loop_cpus"] or "any") for x in runs})
    results["loop_cpus_granted"] = granted
    results["runs"] = [{k: v for k, v in x.items() if k != "processing_ms"} for x in runs]
    results["lost_runs"] = lost
    results["wall_s"] = time.perf_counter() - began
    results["load_average"] = [round(v, 2) for v in os.getloadavg()]
    if args.json:
        print(json.dumps(results, indent=2))
        return
    named = {0: "0 browsers", -1: "1 reader", 1: "1 browser", 3: "3 browsers"}
    print(
        f"console benchmark: {args.rounds} rounds of "
        + ", ".join(named[k] for k in conditions)
        + " (rotated), "
        f"{args.beam_on:g} s of simulated beam per run, monitoring process scheduling "
        f"{results['scheduling']}, loop CPUs {', '.join(results['loop_cpus_granted'])} (granted) "
        f"— {results['machine']}"
    )

    def fmt(q: dict[str, float], d: int = 3) -> str:
        return f"{q['median']:.{d}f} ({q['min']:.{d}f}-{q['max']:.{d}f})"

    for key, c in summary.items():
        name = "1 reader (no browser)" if key == "-1" else f"{key} browser(s)"
        line = (
            f"{name:>21}: {c['frames']:5d} frames, loop p50 {fmt(c['p50_ms'])} ms, "
            f"p99 {fmt(c['p99_ms'])} ms, pooled p99 {c['pooled_p99_ms']:.3f} ms"
        )
        if "p99_ratio_vs_none" in c:
            line += f", p99 ÷ none (same round) {fmt(c['p99_ratio_vs_none'], 2)} (goal ≤ 1.10)"
        print(line)
    for name in (
        "permit_latency",
        "permit_latency_1_browser",
        "permit_latency_3_browsers",
        "live_latency",
    ):
        q = results[name]
        if q["n"]:
            print(
                f"{name.replace('_', ' ')} (capture → browser): p50 {q['p50_ms']:.1f} ms, IQR "
                f"{q['iqr_ms']:.1f} ms, p99 {q['p99_ms']:.1f} ms ({q['n']} samples)"
                + (" (goal ≤ 100 ms p99)" if name == "permit_latency" else "")
            )
    rate = results["live_rate_hz"]
    if rate is not None:
        print(
            "live images on the live-views page while monitoring (while they flow), every "
            "camera in each: "
            f"{fmt(rate, 1)} a second per run (goal ≥ 10)"
        )
    print("the permit's way, per hop (p50 / p99 ms):")
    for name, q in results["permit_hops"].items():
        if q["n"]:
            print(f"  {name:>28}: {q['p50_ms']:7.1f} / {q['p99_ms']:7.1f}")
    slowest = results.get("permit_hops_of_slowest_1pct_ms")
    if slowest:
        print(
            "  the slowest 1 % of states spent (mean ms): "
            + ", ".join(f"{k} {v:.1f}" for k, v in slowest.items())
        )
    lt, tail = results["longtasks"], results.get("push_tail_during_longtask")
    print(
        f"the first page's long tasks (main thread busy > 50 ms): {lt['count']}"
        + (
            f", p50 {lt['p50_ms']:.0f} ms, max {lt['max_ms']:.0f} ms, {lt['total_s']:.2f} s in all"
            if lt["count"]
            else ""
        )
        + (
            f"; of the {tail['states']} slowest push → browser states, "
            f"{tail['in_longtask']} waited on one"
            if tail
            else ""
        )
    )
    # A long task's duration is wall time: one longer than the renderers' processor time could
    # fill was a main thread waiting for a core (starved), not one with that much work.
    print(
        "processor share of the machine per run, median (min-max), all cores = 1 "
        f"({os.cpu_count()} cores):"
    )
    for key, c in summary.items():
        name = "1 reader (no browser)" if key == "-1" else f"{key} browser(s)"
        print(
            f"{name:>23}: monitoring process {fmt(c['cpu_share']['monitoring_process'], 2)}, "
            f"renderers {fmt(c['cpu_share']['renderers'], 2)}, "
            f"machine {fmt(c['cpu_share']['machine'], 2)}"
        )
    print(
        f"load average (1, 5, 15 min) at the start {results['load_average_start']}, "
        f"at the end {results['load_average']}"
    )
    for why in lost:
        print(f"a run ended early and was repeated after positioning again: {why}")
    print(f"run time {results['wall_s']:.0f} s")


if __name__ == "__main__":
    main()
