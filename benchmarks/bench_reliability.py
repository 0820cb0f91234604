"""The kill -9 campaign: SIGKILL a writing SPG process at random moments, then check the records.

Each run starts a writer (a calibration, a monitoring run with the permit on, frame batches,
permit changes and operator actions, each id printed once committed), kills it with SIGKILL
after a random delay, and then, as the next start would:

1. finds every id the writer reported as committed (nothing committed lost);
2. verifies the records: keyed chain, rows, anchor, triggers (the audit verifies);
3. recovers: the monitoring run the kill left open is closed as ended abnormally, the permit
   recorded off (the next start closes the run), and the records verify again.

It prints the count of runs that passed each check (all must pass), the time of the recovery
(median, spread) and, as the peer, the time of a plain ``sqlite3`` ``PRAGMA integrity_check``
of the same file measured in the same run (recovery includes a ``quick_check``).

    uv run --frozen python benchmarks/bench_reliability.py [--runs 200] [--seed 0] [--jobs 1]
        [--json]

``--jobs N`` runs N of the campaign's runs at a time (each in its own directory, with the delay
the seed gives its index, so the runs are those of ``--jobs 1``); the recovery times then include
the other runs' load, and only the pass counts and the ratio measured in the same runs compare.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import platform
import signal
import sqlite3
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from spg.store import MonitoringEnd, PermitState, RecordStore, verify_file

WRITER = textwrap.dedent(
    """
    import sys
    from spg.store import FrameFigures, PermitState, RecordStore

    def say(*words):
        sys.stdout.write(" ".join(str(w) for w in words) + "\\n")
        sys.stdout.flush()

    store = RecordStore.open(sys.argv[1])
    cal = store.record_calibration(
        camera="cam0", station="3", point_ids=["1"], image_mm=[[0.0, 0.0]],
        residuals_mm=[[0.0, 0.0]], parameters={"b11": 1.0}, std_devs={}, sigma0_mm=0.004,
        dof=1, iterations=1, accepted=True,
    )
    say("calibrations", cal)
    mid = store.start_monitoring(calibration_ids=[cal], targets=["1"], tolerance_mm=2.0)
    say("monitoring_runs", mid)
    say("permit_changes", store.record_permit_change(
        state=PermitState.ON, reason="requested", monitoring_id=mid))
    frame = 0
    say("ready")
    for step in range(100000):
        batch = [
            FrameFigures(frame + i, (frame + i) / 50, 0.2, PermitState.ON, 0.1, 0.05, 0.05)
            for i in range(25)
        ]
        frame += 25
        rows = store.record_frames(mid, batch)
        say("monitoring_frames", rows.start, rows.stop - 1)
        say("operator_actions", store.record_operator_action(operator="op", action=f"s{step}"))
    """
)


def one_run(directory: Path, delay_s: float) -> dict[str, object]:
    path = directory / "spg-records.sqlite"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=os.environ | {"PYTHONUNBUFFERED": "1"},
    )
    assert proc.stdout is not None
    lines: list[str] = []
    while True:  # the store is open and the run started; from here a kill may fall anywhere
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError("the writer ended before it was ready")
        lines.append(line)
        if line.startswith("ready"):
            break
    time.sleep(delay_s)
    os.kill(proc.pid, signal.SIGKILL)
    rest, _ = proc.communicate(timeout=60)
    lines += rest.splitlines(keepends=True)
    reported = [line.split() for line in lines if line.endswith("\n") and line[0] != "r"]

    lost = 0
    raw = sqlite3.connect(path)
    try:
        for table, *ids in reported:
            for row_id in ids:
                found = raw.execute(f"SELECT 1 FROM {table} WHERE id = ?", (int(row_id),))
                lost += found.fetchone() is None
    finally:
        raw.close()
    verified = verify_file(path).ok
    t0 = time.perf_counter()
    with RecordStore.open(path) as store:
        recovery = store.recover()
        summary = store.monitoring(1).summary
        closed = summary is not None and summary.end is MonitoringEnd.ENDED_ABNORMALLY
        permit_off = store.permit_changes()[-1].state is PermitState.OFF
    recover_ms = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    raw = sqlite3.connect(path)
    raw.execute("PRAGMA integrity_check").fetchall()
    raw.close()
    peer_ms = (time.perf_counter() - t0) * 1e3
    return {
        "lost": lost,
        "verified": verified,
        "closed": closed and recovery.monitoring_ids == (1,),
        "permit_off": permit_off,
        "verified_after": verify_file(path).ok,
        "recover_ms": recover_ms,
        "peer_ms": peer_ms,
        "frames": max((int(w[2]) for w in reported if w[0] == "monitoring_frames"), default=0),
    }


def run_in_directory(delay_s: float) -> dict[str, object]:
    """One run in a fresh temporary directory (a worker's task); a run that fails to run is
    reported with its error and passes no check."""
    try:
        with tempfile.TemporaryDirectory() as tmp:
            return one_run(Path(tmp), delay_s)
    except Exception as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    delays = [float(rng.uniform(0.0, 1.0)) for _ in range(args.runs)]
    results: list[dict[str, object]] = []
    with concurrent.futures.ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = {pool.submit(run_in_directory, d): k for k, d in enumerate(delays)}
        for future in concurrent.futures.as_completed(futures):
            results.append(future.result())
            k = futures[future]
            print(
                f"run {k + 1} ({len(results)}/{args.runs} done): {json.dumps(results[-1])}",
                file=sys.stderr,
                flush=True,
            )
    ran = [r for r in results if "error" not in r]
    recover = np.array([r["recover_ms"] for r in ran])
    peer = np.array([r["peer_ms"] for r in ran])
    q1, med, q3 = np.percentile(recover, [25, 50, 75])
    p1, pmed, p3 = np.percentile(peer, [25, 50, 75])
    report = {
        "runs": len(results),
        "failed_to_run": len(results) - len(ran),
        "nothing_lost": sum(r["lost"] == 0 for r in ran),
        "verified": sum(bool(r["verified"]) for r in ran),
        "run_closed_abnormally": sum(bool(r["closed"]) for r in ran),
        "permit_recorded_off": sum(bool(r["permit_off"]) for r in ran),
        "verified_after_recovery": sum(bool(r["verified_after"]) for r in ran),
        "frames_committed_median": float(np.median([r["frames"] for r in ran])),
        "recovery_ms": {"median": float(med), "iqr": float(q3 - q1)},
        "peer_integrity_check_ms": {"median": float(pmed), "iqr": float(p3 - p1)},
        "ratio_recovery_to_peer": float(med / pmed) if pmed > 0 else None,
        "jobs": args.jobs,
        "machine": {
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "load_average": list(os.getloadavg()),
        },
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(f"kill -9 campaign: {report['runs']} runs (seed {args.seed}, {args.jobs} at a time)")
    for key in (
        "failed_to_run",
        "nothing_lost",
        "verified",
        "run_closed_abnormally",
        "permit_recorded_off",
        "verified_after_recovery",
    ):
        print(f"  {key.replace('_', ' ')}: {report[key]} of {report['runs']}")
    ratio = report["ratio_recovery_to_peer"]
    print(
        f"  recovery at the next start: median {med:.1f} ms (IQR {q3 - q1:.1f}); peer sqlite3 "
        f"integrity_check {pmed:.2f} ms (IQR {p3 - p1:.2f}); ratio {ratio:.1f}"
    )


if __name__ == "__main__":
    main()
