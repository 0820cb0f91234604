"""Benchmark: records written per second per room, SQLite vs PostgreSQL, with 1 and 4 rooms.

Each room is a separate process with its own :class:`~spg.store.RecordStore`, as with rooms
running ``spg`` at once against one database.  All rooms start together and write for
``--seconds``; a room's rate is the number of write transactions it committed per second:

* ``record``: one audited record per transaction (``record_operator_action``), the workflow's
  typical write (calibrations, checks, iterations, permit changes);
* ``frames``: one batch of 50 monitoring frames per transaction (``record_frames``), the
  monitoring loop's write; frames per second are 50 × the rate.

Every write of every room is serialised by the one audit chain of the database (a write lock:
SQLite's ``BEGIN IMMEDIATE``, PostgreSQL's advisory lock; ``docs/RECORDS.md``), so with more
rooms each room's share falls; the figure to compare with is the monitoring need of 25-120
frames/s per room (thesis §8.5), i.e. 0.5-2.4 batches/s.  Both databases commit durably (SQLite
``synchronous=FULL``; PostgreSQL ``fsync=on``, ``synchronous_commit=on``) on the same disk.  The
PostgreSQL server is started here from its binaries (``tests/_postgres.py``).  Each figure is the
median and interquartile range over rooms × repeats; the ratio is PostgreSQL / SQLite in the
same run.  After each run the audit chain is verified.

    uv run --frozen python benchmarks/bench_store_rooms.py [--seconds 3] [--repeats 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests._postgres import find_binaries, running_server

from spg.store import RecordStore

ROOM = textwrap.dedent(
    """
    import sys, time
    from spg.store import FrameFigures, PermitState, RecordStore

    url, room, kind, seconds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    with RecordStore.open(url) as store:
        cal = store.record_calibration(
            camera=f"{room}-cam", station=f"{room}-1", point_ids=["1"], image_mm=[[0.0, 0.0]],
            residuals_mm=[[0.0, 0.0]], parameters={"b11": 1.0}, std_devs={}, sigma0_mm=0.004,
            dof=1, iterations=1, accepted=True,
        )
        mid = store.start_monitoring(calibration_ids=[cal], targets=["1"], tolerance_mm=2.0)
        print("ready", flush=True)
        sys.stdin.readline()  # every room starts at the same moment
        start = time.perf_counter()
        end, n, frame = start + seconds, 0, 0
        while time.perf_counter() < end:
            if kind == "frames":
                batch = [
                    FrameFigures(frame + i, (frame + i) / 50, 0.2, PermitState.ON, 0.1, 0.05, 0.05)
                    for i in range(50)
                ]
                store.record_frames(mid, batch)
                frame += 50
            else:
                store.record_operator_action(operator=room, action="tick", detail={"n": n})
            n += 1
        print(n / (time.perf_counter() - start))
    """
)


def run_rooms(url: str, rooms: int, kind: str, seconds: float) -> list[float]:
    """Start ``rooms`` writer processes together; return each room's rate (writes/s)."""
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", ROOM, url, f"room{k}", kind, str(seconds)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k in range(rooms)
    ]
    for proc in procs:  # wait until every room has opened its store
        assert proc.stdout is not None
        if proc.stdout.readline().strip() != "ready":
            raise RuntimeError(f"a room failed to start: {proc.communicate()[1]}")
    for proc in procs:
        assert proc.stdin is not None
        proc.stdin.write("go\n")
        proc.stdin.flush()
    rates = []
    for proc in procs:
        out, err = proc.communicate(timeout=120 + seconds)
        if proc.returncode != 0:
            raise RuntimeError(f"a room failed: {err}")
        rates.append(float(out.strip()))
    with RecordStore.open(url, create=False, migrate=False) as store:
        report = store.verify()
    if not report.ok:
        raise RuntimeError(f"audit chain broken after the run: {report.reason}")
    return rates


def spread(samples: list[float]) -> dict[str, float]:
    q1, median, q3 = np.percentile(samples, [25, 50, 75])
    return {"median": float(median), "iqr": float(q3 - q1), "n": len(samples)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if find_binaries() is None:
        raise SystemExit("bench_store_rooms: no PostgreSQL server binaries (initdb, pg_ctl) found")

    results: dict[str, dict[str, object]] = {}
    with running_server(durable=True) as server, tempfile.TemporaryDirectory() as tmp:
        for kind in ("record", "frames"):
            for rooms in (1, 4):
                samples: dict[str, list[float]] = {"sqlite": [], "postgresql": []}
                for repeat in range(args.repeats):
                    for backend in samples:
                        if backend == "sqlite":
                            url = str(Path(tmp) / f"{kind}-{rooms}-{repeat}.sqlite")
                        else:
                            url = server.create_database(f"bench_{kind}_{rooms}_{repeat}")
                        RecordStore.open(url).close()
                        samples[backend] += run_rooms(url, rooms, kind, args.seconds)
                sq, pg = spread(samples["sqlite"]), spread(samples["postgresql"])
                results[f"{kind}, {rooms} room(s)"] = {
                    "sqlite_per_room_per_s": sq,
                    "postgresql_per_room_per_s": pg,
                    "ratio_postgresql_over_sqlite": pg["median"] / sq["median"],
                }
    meta = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "seconds": args.seconds,
        "repeats": args.repeats,
    }
    if args.json:
        print(json.dumps({"meta": meta, "results": results}, indent=2))
        return
    print(f"records written per second per room ({meta})")
    for name, r in results.items():
        sq = r["sqlite_per_room_per_s"]
        pg = r["postgresql_per_room_per_s"]
        assert isinstance(sq, dict) and isinstance(pg, dict)
        print(
            f"{name:<20} SQLite {sq['median']:8.1f}/s (IQR {sq['iqr']:6.1f})   "
            f"PostgreSQL {pg['median']:8.1f}/s (IQR {pg['iqr']:6.1f})   "
            f"PG/SQLite {r['ratio_postgresql_over_sqlite']:.2f}"
        )


if __name__ == "__main__":
    main()
