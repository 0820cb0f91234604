"""Benchmark: simulated camera grabs and the frame guard (issue 5).

Measures, in one run:

* a guarded grab of three simulated thesis cameras (512 × 512) in the treatment scene (eight
  reference and six chair targets each, breathing sway) and in the calibration scene (20 control
  targets each) — the simulator should cost a few milliseconds per grab;
* the frame guard alone on three 512 × 512 frames and on three 2048 × 1536 frames, against the
  peer it avoids: a CRC-32 of every pixel (``zlib.crc32`` on the whole image, the obvious way to
  spot a repeated image) in the same run.

Prints median and spread (interquartile range, 5th-95th percentile) in microseconds and one
JSON object with run metadata.  Usage: ``uv run --frozen python benchmarks/bench_cameras.py``.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import zlib

import numpy as np

from _timing import repeat_argument, timeit
from spg.devices.frame_guard import FrameGuard, GuardSettings
from spg.devices.protocols import Frame
from spg.room.model import SceneContents, standard_room
from spg.sim.cameras import simulated_rig
from spg.sim.patient_motion import PatientMotionModel


def _guard_case(shape: tuple[int, int], repeat: int) -> tuple[dict[str, float], dict[str, float]]:
    rng = np.random.default_rng(0)
    cams = ("cam1", "cam2", "cam3")
    images = [rng.integers(0, 40, shape, dtype=np.uint8) for _ in range(6)]
    guard = FrameGuard(cams, GuardSettings(frame_interval_s=0.04))
    k = [0]

    def grab() -> tuple[Frame, ...]:
        n = k[0]
        k[0] += 1
        return tuple(Frame(c, n, 0.04 * n, images[(n + j) % 6]) for j, c in enumerate(cams))

    frames = [grab() for _ in range(repeat + repeat // 20 + 5)]
    it = iter(frames)
    guarded = timeit(lambda: guard.validate(next(it)), repeat)
    whole = timeit(lambda: [zlib.crc32(f.image) for f in frames[0]], repeat)
    return guarded, whole


def main() -> None:
    repeat = repeat_argument(__doc__, 300)
    room = standard_room()
    results: dict[str, object] = {}
    treat = simulated_rig(room, seed=1, motion=PatientMotionModel.breathing(0.2))
    results["sim_grab_treatment_3x512"] = timeit(treat.grab, repeat)
    calib = simulated_rig(room, seed=1, contents=SceneContents.calibration())
    results["sim_grab_calibration_3x512"] = timeit(calib.grab, repeat)
    for label, shape in (("3x512", (512, 512)), ("3x2048x1536", (1536, 2048))):
        guarded, whole = _guard_case(shape, 10 * repeat)
        results[f"guard_{label}"] = guarded
        results[f"crc32_whole_images_{label}"] = whole
        results[f"guard_vs_crc32_ratio_{label}"] = guarded["median_us"] / whole["median_us"]
    for name, value in results.items():
        if isinstance(value, dict):
            print(
                f"{name:34s} median {value['median_us']:9.1f} µs  IQR {value['iqr_us']:7.1f}  "
                f"p05-p95 {value['p05_us']:8.1f}-{value['p95_us']:8.1f}"
            )
        else:
            print(f"{name:34s} {value:.3f}")
    meta = {
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }
    print(json.dumps({"benchmark": "cameras", "meta": meta, "results": results}, default=float))


if __name__ == "__main__":
    main()
