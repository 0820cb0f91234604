"""Beam-hold latency in a configured room: the chair moves the phantom through the tolerance.

A room with real devices has no simulator truth, so both instants come from the devices' own
read-backs, each on the host's monotonic clock (``time.monotonic``):

* **the true crossing**: while the chair moves the phantom at its own speed, the chair driver's
  read-back (``Chair.position``) is polled; each reading is stamped with the middle of its
  request and reply.  The chair's kinematics (:mod:`spg.room.chair`) turn each reading into the
  displacement of the phantom's targets, hidden target and entry point from where monitoring
  started; the crossing is interpolated linearly between the last reading inside the tolerance
  and the first outside it.  Its resolution is the interval between two readings.
* **the relay opening**: the interlock driver's read-back (``CheckedInterlock.read_back``) is
  polled as fast as the link answers; the opening is stamped with the end of the first request
  that read the contact open (an upper bound), its resolution the time since the start of the
  last request that read it closed.

The latency is the difference; median, p99 and worst over the crossings are reported against
``latency_ms`` (TG-142: 100 ms), with both resolutions.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from spg.devices.protocols import PermitState
from spg.errors import SPGError
from spg.geometry.motion import PatientMotion
from spg.geometry.validate import FloatArray
from spg.room.chair import ChairAxes, beam_from_patient
from spg.workflow.monitoring.run import MonitoringReference, MonitoringSettings, run_monitoring
from spg.workflow.operator import Ask
from spg.workflow.qa._measure import (
    LATENCY_ATTEMPTS,
    LATENCY_OPEN_WAIT_S,
    LATENCY_PRE_ROLL_S,
    PhantomFix,
    ended_on_host,
    judge_latency,
    locate_phantom,
    monitoring_reference,
)
from spg.workflow.qa.daily import place_phantom
from spg.workflow.qa.environment import ChairKinematics, CheckedInterlock
from spg.workflow.qa.types import QAContext, QAResult

__all__ = ["chair_crossings", "crossing_time_s"]

_NAME = "beam-hold-latency"
#: Pause between two chair position read-backs, s (the link's round trip comes on top).
_CHAIR_POLL_S = 0.002
#: Pause between two relay read-backs, s: the loop and the interlock's keeper share the link.
_RELAY_POLL_S = 0.001


@dataclass
class _Poller:
    """Reads a device on a thread until stopped: ``(t_request, t_reply, value)`` each time."""

    read: Callable[[], object]
    pause_s: float = 0.0
    samples: list[tuple[float, float, object]] = field(default_factory=list)
    error: str = ""

    def __post_init__(self) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="qa-read-back", daemon=True)

    def start(self) -> _Poller:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                value = self.read()
            except SPGError as exc:
                self.error = str(exc)
                return
            self.samples.append((t0, time.monotonic(), value))
            if self.pause_s:
                time.sleep(self.pause_s)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


def _displacement_mm(
    start: ChairAxes, now: ChairAxes, points_beam_mm: FloatArray, chair: ChairKinematics
) -> float:
    """How far the chair's move from ``start`` to ``now`` took the farthest point, mm."""
    M = beam_from_patient(now, chair.geometry) @ np.linalg.inv(
        beam_from_patient(start, chair.geometry)
    )
    moved = points_beam_mm @ M[:3, :3].T + M[:3, 3]
    return float(np.linalg.norm(moved - points_beam_mm, axis=1).max())


def crossing_time_s(
    times_s: FloatArray, displacements_mm: FloatArray, tolerance_mm: float
) -> tuple[float, float] | None:
    """When the displacement first reached ``tolerance_mm``, interpolated linearly between the
    two readings around it, and the interval between them (its resolution), s; ``None`` when it
    never did.

    Parameters
    ----------
    times_s : (N,) array
        Reading times, increasing.
    displacements_mm : (N,) array
        The displacement at each reading.
    """
    d = np.asarray(displacements_mm, dtype=np.float64)
    t = np.asarray(times_s, dtype=np.float64)
    beyond = np.flatnonzero(d >= tolerance_mm)
    if beyond.size == 0 or beyond[0] == 0:
        return None
    k = int(beyond[0])
    f = (tolerance_mm - d[k - 1]) / (d[k] - d[k - 1])
    return float(t[k - 1] + f * (t[k] - t[k - 1])), float(t[k] - t[k - 1])


@dataclass(frozen=True)
class _Crossing:
    latency_s: float | None
    note: str
    chair_resolution_s: float = math.nan
    relay_resolution_s: float = math.nan
    speed_mm_s: float = math.nan

    @property
    def host_too_slow(self) -> bool:
        """Monitoring ended on the host's load, not on the crossing."""
        return self.latency_s is None and ended_on_host(self.note)


def chair_crossings(qa: QAContext) -> QAResult:
    """Worst time from the crossing (chair read-back) to the relay opening (its read-back), ms."""
    tol = qa.tolerances.latency_ms
    ctx = qa.ctx
    try:
        chair = qa.env.chair_for(_NAME)
        open_interlock = qa.env.interlock_for(_NAME)
        phantom = qa.env.placed_phantom_for(_NAME)
        cameras = ctx.calibrated_cameras()
        place_phantom(qa, "monthly QA: beam-hold latency, the chair moves it through the tolerance")
        phantom.seat()
        fix = locate_phantom(ctx, phantom.plan, cameras)
    except SPGError as exc:
        return QAResult.failed(_NAME, tol, "ms", str(exc))
    tolerance_mm = qa.env.monitoring_tolerance_mm
    distance = 2.0 * tolerance_mm + 1.0
    count = qa.tolerances.latency_repeats * len(qa.tolerances.latency_speeds_mm_s)
    qa.ask(
        Ask.CONFIRM_QA_CROSSINGS,
        f"{count} moves of {distance:g} mm and back along X, Y and Z at the chair's speed, "
        "with the beam permit on (no beam)",
    )
    reference = monitoring_reference(fix, phantom.plan, phantom.target_diameter_mm)
    points = np.vstack([fix.points_beam_mm, reference.tumour_beam_mm, reference.entry_beam_mm])
    axes = np.eye(3)
    phases = np.random.default_rng(14)
    results: list[_Crossing] = []
    repeated = 0
    for run in range(count):
        motion = PatientMotion(distance * axes[run % 3])
        try:
            for _attempt in range(LATENCY_ATTEMPTS):
                one = _one(
                    qa, chair, open_interlock, fix, reference, points, motion, phases.uniform()
                )
                if not one.host_too_slow:
                    break
                repeated += 1
        except SPGError as exc:
            return QAResult.failed(_NAME, tol, "ms", f"crossing {run + 1}: {exc}")
        repeated -= one.host_too_slow  # its last attempt is reported as not judged
        results.append(one)
    measured = [r for r in results if r.latency_s is not None]
    qa.memo["latencies_ms"] = [1000.0 * r.latency_s for r in measured if r.latency_s is not None]
    qa.memo["resolutions_ms"] = [
        (1000.0 * r.chair_resolution_s, 1000.0 * r.relay_resolution_s) for r in measured
    ]
    return _judge(results, tolerance_mm, tol, repeated)


def _judge(results: list[_Crossing], tolerance_mm: float, tol: float, repeated: int) -> QAResult:
    measured = [r for r in results if r.latency_s is not None]
    latencies = [1000.0 * r.latency_s for r in measured if r.latency_s is not None]
    faults: list[str] = []
    host: list[str] = []  # not judged: every attempt ended on the host's load
    for k, r in enumerate(results):
        if r.note:
            (host if r.host_too_slow else faults).append(f"crossing {k + 1}: {r.note}")
    detail = ""
    if measured:
        a = np.asarray(latencies)
        # A crossing read back too coarsely (a loaded host) has no speed of its own.
        speeds = [r.speed_mm_s for r in measured if math.isfinite(r.speed_mm_s)]
        speed = f"{np.median(speeds):.1f}" if speeds else "(read back too coarsely for a speed)"
        detail = (
            f"{len(latencies)} crossings of {tolerance_mm:g} mm by the chair at "
            f"{speed} mm/s: median "
            f"{np.percentile(a, 50):.1f} ms, p99 {np.percentile(a, 99):.1f} ms, worst "
            f"{a.max():.1f} ms (crossing from the chair's read-back → relay read-back open; host "
            "monotonic clock; resolution chair ≤ "
            f"{1000 * max(r.chair_resolution_s for r in measured):.1f} ms, relay "
            f"≤ {1000 * max(r.relay_resolution_s for r in measured):.1f} ms)"
        )
        if repeated:
            detail += f"; {repeated} crossing(s) repeated: the host was too slow for the cameras"
    return judge_latency(_NAME, latencies, faults, host, tol, detail)


def _one(
    qa: QAContext,
    chair: ChairKinematics,
    open_interlock: Callable[[], CheckedInterlock],
    fix: PhantomFix,
    reference: MonitoringReference,
    points: FloatArray,
    motion: PatientMotion,
    phase: float,
) -> _Crossing:
    """One crossing and the way back (see the module notes)."""
    ctx = qa.ctx
    dt = qa.env.frame_interval_s
    interlock = open_interlock()
    start = ctx.chair.position()
    moved: list[object] = []

    def mover() -> None:
        waited = 0.0
        while interlock.state is not PermitState.ON and waited < 5.0:
            time.sleep(0.002)
            waited += 0.002
        if interlock.state is not PermitState.ON:
            return
        time.sleep(LATENCY_PRE_ROLL_S + phase * dt)
        try:
            moved.append(ctx.chair.move(motion))
        except SPGError as exc:
            moved.append(exc)

    chair_reads = _Poller(ctx.chair.position, _CHAIR_POLL_S).start()
    relay_reads = _Poller(interlock.read_back, _RELAY_POLL_S).start()
    thread = threading.Thread(target=mover, name="qa-chair-crossing", daemon=True)
    duration = float(np.linalg.norm(motion.translation)) / chair.speed_mm_s
    try:
        thread.start()
        summary = run_monitoring(
            ctx.rig,
            interlock,
            list(ctx.calibrated_cameras().values()),
            reference,
            [fix.thresholds[n] for n in ctx.calibrated_cameras()],
            permit_reason="monthly QA: beam-hold latency, the chair crosses (no beam)",
            settings=MonitoringSettings(
                tolerance_mm=qa.env.monitoring_tolerance_mm,
                frame_interval_s=dt,
                max_frames=int((LATENCY_PRE_ROLL_S + 2.0 * duration + 2.0) / dt),
                realtime=qa.env.realtime,
            ),
            camera_names=list(ctx.calibrated_cameras()),
        )
        thread.join(duration * 3.0 + 10.0)
        deadline = time.monotonic() + LATENCY_OPEN_WAIT_S
        while time.monotonic() < deadline and not any(v is False for *_, v in relay_reads.samples):
            time.sleep(0.005)
    finally:
        relay_reads.stop()
        chair_reads.stop()
        interlock.close()
    failure = next((m for m in moved if isinstance(m, BaseException)), None)
    if failure is not None:
        raise failure
    if moved:
        ctx.chair.move(PatientMotion(-np.asarray(motion.translation)))  # back to the start
    if summary.end.value != "movement":
        return _Crossing(None, f"monitoring ended {summary.end.value}: {summary.reason}")
    if chair_reads.error or relay_reads.error:
        return _Crossing(None, f"a read-back failed: {chair_reads.error or relay_reads.error}")
    return _measure(chair, start, points, chair_reads.samples, relay_reads.samples, qa)


def _measure(
    chair: ChairKinematics,
    start: ChairAxes,
    points: FloatArray,
    chair_samples: list[tuple[float, float, object]],
    relay_samples: list[tuple[float, float, object]],
    qa: QAContext,
) -> _Crossing:
    tolerance_mm = qa.env.monitoring_tolerance_mm
    times = np.array([(t0 + t1) / 2.0 for t0, t1, _ in chair_samples])
    shifts = np.array(
        [_displacement_mm(start, a, points, chair) for *_, a in chair_samples]  # type: ignore[arg-type]
    )
    crossing = crossing_time_s(times, shifts, tolerance_mm)
    if crossing is None:
        return _Crossing(None, "the chair's read-back never showed the tolerance crossed")
    t_cross, chair_res = crossing
    closed = [k for k, (*_, v) in enumerate(relay_samples) if v is True]
    if not closed:
        return _Crossing(None, "the relay's read-back never showed the contact closed")
    open_k = closed[-1] + 1
    if open_k >= len(relay_samples):
        return _Crossing(None, "the relay's read-back never showed the contact open")
    opened = relay_samples[open_k][1]
    closed_before = relay_samples[open_k - 1][0]
    inside = np.flatnonzero((shifts > 0.05) & (shifts < tolerance_mm))
    speed = math.nan
    if inside.size >= 2:
        k0, k1 = int(inside[0]), int(inside[-1])
        speed = (shifts[k1] - shifts[k0]) / max(times[k1] - times[k0], 1e-9)
    if opened < t_cross:
        return _Crossing(
            None, f"the relay read open {1000 * (t_cross - opened):.0f} ms before the crossing"
        )
    return _Crossing(opened - t_cross, "", chair_res, opened - closed_before, float(speed))
