"""What the test suite's store template saves: opening a fresh SQLite record store with every
Alembic revision run (what ``RecordStore.open`` does) against the same open with the schema at head
replayed from the suite's session template (``tests/_store_template.py``, the fixture of
``tests/conftest.py``).

Both open a new file in the same directory, with a records key, the ``store.migrated`` audit
entry and the anchor file, alternating within each round; the figure is the median and the
interquartile range of each, and their ratio, measured in the same run.  Several hundred tests
open a fresh store, so the difference times that count is the suite time saved.

    uv run --frozen python benchmarks/bench_suite_store.py [--repeats N] [--json]
"""

from __future__ import annotations

import argparse
import json
import platform
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests._store_template import replaying_upgrade

import spg.store.core
from spg.store import RecordStore
from spg.store.migrate import upgrade


def spread(samples: list[float]) -> dict[str, float]:
    q1, median, q3 = np.percentile(samples, [25, 50, 75])
    return {"median_ms": float(median) * 1e3, "iqr_ms": float(q3 - q1) * 1e3, "n": len(samples)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="stores opened each way")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    replaying = replaying_upgrade(upgrade)
    times: dict[str, list[float]] = {"alembic": [], "template": []}
    with tempfile.TemporaryDirectory() as tmp:
        spg.store.core.upgrade = replaying  # the template is captured (and checked) here
        RecordStore.open(Path(tmp) / "warm-template.sqlite").close()
        spg.store.core.upgrade = upgrade
        RecordStore.open(Path(tmp) / "warm-alembic.sqlite").close()
        for i in range(args.repeats):
            for way, hook in (("alembic", upgrade), ("template", replaying)):
                spg.store.core.upgrade = hook
                start = time.perf_counter()
                RecordStore.open(Path(tmp) / f"{way}-{i}.sqlite").close()
                times[way].append(time.perf_counter() - start)
        spg.store.core.upgrade = upgrade
    alembic, template = spread(times["alembic"]), spread(times["template"])
    result = {
        "python": sys.version.split()[0],
        "sqlite": sqlite3.sqlite_version,
        "machine": platform.machine(),
        "alembic": alembic,
        "template": template,
        "ratio_alembic_over_template": alembic["median_ms"] / template["median_ms"],
        "saved_ms_per_store": alembic["median_ms"] - template["median_ms"],
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for way in ("alembic", "template"):
            r = result[way]
            print(f"{way:>9}: {r['median_ms']:8.1f} ms median (IQR {r['iqr_ms']:.1f}), n={r['n']}")
        print(
            f"    ratio: {result['ratio_alembic_over_template']:.1f}x; "
            f"{result['saved_ms_per_store']:.0f} ms saved per fresh store"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
