"""Benchmark of the record store: frame batches, single records, verification.

Monitoring produces 25-120 frames/s (thesis §8.5); the workflow hands them to the store in
batches.  Each figure is the median and the spread (interquartile range) over repeats, with the
ratio against plain ``sqlite3`` ``executemany`` + commit of the same rows in the same WAL /
synchronous=FULL mode, measured in the same run (the price of validation, ORM and audit chain).

    uv run --frozen python benchmarks/bench_store.py [--json]
"""

from __future__ import annotations

import argparse
import json
import platform
import sqlite3
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import sqlalchemy

from spg.store import FrameFigures, PermitState, RecordStore


def spread(samples: list[float]) -> dict[str, float]:
    q1, median, q3 = np.percentile(samples, [25, 50, 75])
    return {"median": float(median), "iqr": float(q3 - q1), "n": len(samples)}


def timed(fn: Callable[[], object], repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


def frames(first: int, n: int, rng: np.random.Generator) -> list[FrameFigures]:
    return [
        FrameFigures(
            frame=first + i,
            timestamp_s=(first + i) / 50.0,
            processing_ms=float(rng.uniform(0.1, 0.3)),
            permit=PermitState.ON,
            max_displacement_mm=float(rng.uniform(0, 1)),
            tumour_displacement_mm=float(rng.uniform(0, 1)),
            entry_displacement_mm=float(rng.uniform(0, 1)),
        )
        for i in range(n)
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--batch", type=int, default=50, help="frames per batch")
    parser.add_argument("--repeats", type=int, default=60)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    results: dict[str, object] = {
        "python": sys.version.split()[0],
        "sqlite": sqlite3.sqlite_version,
        "sqlalchemy": sqlalchemy.__version__,
        "machine": platform.machine(),
        "batch": args.batch,
    }
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.sqlite"
        store = RecordStore.open(path)
        cal = store.record_calibration(
            camera="cam0", station="3", point_ids=["1"], image_mm=[[0.0, 0.0]],
            residuals_mm=[[0.0, 0.0]], parameters={"b11": 1.0}, std_devs={}, sigma0_mm=0.004,
            dof=1, iterations=1, accepted=True,
        )  # fmt: skip
        mid = store.start_monitoring(calibration_ids=[cal], targets=["1"], tolerance_mm=2.0)
        next_frame = [0]

        def store_batch() -> None:
            store.record_frames(mid, frames(next_frame[0], args.batch, rng))
            next_frame[0] += args.batch

        batch_s = timed(store_batch, args.repeats)
        single_s = timed(
            lambda: store.record_permit_change(state=PermitState.OFF, reason="bench"),
            args.repeats,
        )
        while next_frame[0] < 10_000:
            store_batch()
        verify_s = timed(lambda: store.verify(), 3)
        store.close()

        raw_path = Path(tmp) / "raw.sqlite"
        raw = sqlite3.connect(raw_path, isolation_level=None)
        raw.execute("PRAGMA journal_mode=WAL")
        raw.execute("PRAGMA synchronous=FULL")
        raw.execute(
            "CREATE TABLE f (id INTEGER PRIMARY KEY, m INTEGER, frame INTEGER, t REAL, ms REAL,"
            " d REAL, dt REAL, de REAL, permit TEXT, fault TEXT)"
        )
        raw_next = [0]

        def raw_batch() -> None:
            rows = [
                (mid, f.frame, f.timestamp_s, f.processing_ms, f.max_displacement_mm,
                 f.tumour_displacement_mm, f.entry_displacement_mm, "on", None)
                for f in frames(raw_next[0], args.batch, rng)
            ]  # fmt: skip
            raw_next[0] += args.batch
            raw.execute("BEGIN IMMEDIATE")
            raw.executemany(
                "INSERT INTO f (m, frame, t, ms, d, dt, de, permit, fault)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                rows,
            )
            raw.execute("COMMIT")

        raw_s = timed(raw_batch, args.repeats)
        raw.close()

    batch = spread([s * 1e3 for s in batch_s])
    raw_batch_ms = spread([s * 1e3 for s in raw_s])
    results |= {
        "frames_batch_ms": batch,
        "frames_per_s": args.batch / (batch["median"] / 1e3),
        "sqlite3_executemany_batch_ms": raw_batch_ms,
        "ratio_vs_sqlite3": batch["median"] / raw_batch_ms["median"],
        "single_record_ms": spread([s * 1e3 for s in single_s]),
        "verify_10k_frames_s": spread(verify_s),
    }
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"record store benchmark (python {results['python']}, sqlite {results['sqlite']})")
    print(
        f"  record_frames, {args.batch} frames: median {batch['median']:.2f} ms "
        f"(IQR {batch['iqr']:.2f}), {results['frames_per_s']:.0f} frames/s"
    )
    print(
        f"  sqlite3 executemany, same rows: median {raw_batch_ms['median']:.2f} ms "
        f"(IQR {raw_batch_ms['iqr']:.2f}); ratio {results['ratio_vs_sqlite3']:.1f}x"
    )
    single = results["single_record_ms"]
    assert isinstance(single, dict)
    print(
        f"  one record (permit change): median {single['median']:.2f} ms (IQR {single['iqr']:.2f})"
    )
    ver = results["verify_10k_frames_s"]
    assert isinstance(ver, dict)
    print(f"  verify, ~10k frames + {args.repeats} records: median {ver['median']:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
