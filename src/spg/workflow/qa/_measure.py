"""Locating the QA phantom from one grab, and tracking it frame by frame (shared by the tests).

The phantom's reference targets are matched between the cameras (§4.3.2) and named by their
pattern of distances in its plan, as automatic positioning names a patient's (§8.4.1); tracking
names them again near their expected positions (§8.4.5).  The scan → beam transform is the
rigid least-squares fit of Eq. 8.1-8.2 with the scale held at 1 (a phantom does not shrink).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from spg.config.qa import NOT_RUN
from spg.devices.protocols import Frame
from spg.errors import SPGError
from spg.geometry.dlt import DLTCamera
from spg.geometry.intersection import intersect
from spg.geometry.similarity import ScaleMode
from spg.geometry.similarity_fit import SimilarityFit, fit_similarity
from spg.geometry.validate import FloatArray
from spg.identify.matching import MatchSettings, match_targets
from spg.identify.pattern import name_by_pattern
from spg.identify.predicted import identify_by_prediction
from spg.room.plan import Plan
from spg.workflow._capture import Capture, capture
from spg.workflow.context import WorkflowContext
from spg.workflow.monitoring.types import MonitoringReference
from spg.workflow.qa.types import QAResult

__all__ = [
    "HOST_TOO_SLOW",
    "LATENCY_ATTEMPTS",
    "LATENCY_OPEN_WAIT_S",
    "LATENCY_PRE_ROLL_S",
    "PhantomFix",
    "PhantomNotFound",
    "ended_on_host",
    "judge_latency",
    "locate_phantom",
    "monitoring_reference",
    "rotation_angle_deg",
    "track",
]

# The beam-hold latency tests (simulated room: monthly; configured room: crossings).
#: The phantom starts to move this long after monitoring began (plus a random part of a frame), s.
LATENCY_PRE_ROLL_S = 0.4
#: How long a latency test waits for the relay's read-back to show the contact open, s.
LATENCY_OPEN_WAIT_S = 2.0
#: A crossing whose monitoring ended on the host's load (a dropped or late frame, a missed
#: heartbeat) before the phantom crossed measured the host, not the latency: it is repeated, at
#: most this often, and the repetition reported.
LATENCY_ATTEMPTS = 3
_HOST_SIGNS = ("dropped", " ms old", "heartbeat missed", "no heartbeat within")
#: The relay not doing what it was commanded, in an end reason: never the host's load, whatever
#: else the reason names.
_RELAY_SIGNS = ("still reads CLOSED", "did not close on command")
#: How the detail of a latency test begins, after "not run: ", when some crossing could not be
#: judged because every attempt ended on the host's load and no crossing failed.
HOST_TOO_SLOW = "not judged, the host was too slow for the cameras"


def ended_on_host(reason: str) -> bool:
    """Whether a monitoring run's end reason is the host's load (a dropped or late frame, a
    missed heartbeat, the permit refused for a late first heartbeat) rather than the phantom or
    the relay.
    """
    return any(s in reason for s in _HOST_SIGNS) and not any(s in reason for s in _RELAY_SIGNS)


def judge_latency(
    name: str,
    latencies_ms: list[float],
    faults: list[str],
    host: list[str],
    tolerance_ms: float,
    measured: str,
) -> QAResult:
    """The beam-hold latency test's decision on what its crossings measured.

    Parameters
    ----------
    name : str
        The test.
    latencies_ms : list of float
        The crossings measured, ms.
    faults : list of str
        What went wrong in crossings that measured nothing (the relay never opened, …).
    host : list of str
        Crossings not judged: every attempt ended on the host's load before the crossing.
    tolerance_ms : float
        ``latency_ms``.
    measured : str
        What was measured (median, p99, worst, …), for the detail.

    Returns
    -------
    QAResult
        Failed when a measured crossing is out of tolerance or a crossing went wrong; else
        not run ("not judged") when a crossing could not be judged on the host's load — never
        passed on the crossings that remained —; else judged on the worst crossing.
    """
    worst = max(latencies_ms) if latencies_ms else None
    detail = "; ".join(p for p in (measured, *faults, *host) if p)
    if faults or (worst is not None and worst > tolerance_ms):
        return QAResult(name, False, worst, tolerance_ms, "ms", detail or "nothing measured")
    if host:
        why = f"{HOST_TOO_SLOW} ({len(host)} crossing(s) of {len(host) + len(latencies_ms)})"
        return QAResult(name, False, worst, tolerance_ms, "ms", f"{NOT_RUN}{why}: {detail}")
    if worst is None:
        return QAResult.failed(name, tolerance_ms, "ms", "no crossing was measured")
    return QAResult.judge(name, worst, tolerance_ms, "ms", detail)


_MIN_TARGETS = 4


class PhantomNotFound(SPGError):
    """The phantom's targets could not be found or named in the images."""


@dataclass(frozen=True)
class PhantomFix:
    """The phantom located in one grab.

    Attributes
    ----------
    ids : tuple of str
        Reference targets named and intersected.
    points_beam_mm : (K, 3) ndarray
        Their intersected positions, beam mm.
    fit : SimilarityFit
        ``beam_from_scan`` (scale 1).
    thresholds : dict of str to int
    timestamp_s : float
        The grab's capture time.
    seen : (C, K) ndarray of bool
        Which camera saw which target.
    """

    ids: tuple[str, ...]
    points_beam_mm: FloatArray
    fit: SimilarityFit
    thresholds: dict[str, int]
    timestamp_s: float
    seen: NDArray[np.bool_]

    def target_beam_mm(self, plan: Plan) -> FloatArray:
        """The plan's tumour (the phantom's hidden target) where this fix puts it, mm."""
        return np.asarray(self.fit.apply(plan.tumour_scan[None])[0], dtype=np.float64)


def monitoring_reference(fix: PhantomFix, plan: Plan, diameter_mm: float) -> MonitoringReference:
    """The phantom monitored where ``fix`` found it: its targets, hidden target and entry point."""
    _, entry = plan.entry()
    moved = fix.fit.apply(np.vstack([plan.tumour_scan, entry]))
    return MonitoringReference(
        target_ids=fix.ids,
        targets_beam_mm=fix.points_beam_mm,
        tumour_beam_mm=moved[0],
        entry_beam_mm=moved[1],
        diameters_mm=diameter_mm,
        seen=fix.seen,
        plan_id="QA phantom",
    )


def rotation_angle_deg(R: FloatArray) -> float:
    """The angle of a rotation matrix, degrees."""
    cos = (float(np.trace(R)) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


def _fit(plan: Plan, ids: tuple[str, ...], points: FloatArray) -> SimilarityFit:
    index = {i: k for k, i in enumerate(plan.reference_ids)}
    scan = plan.references_scan[[index[i] for i in ids]]
    return fit_similarity(
        scan, points, source="scan", target="beam", ids=ids, scale=ScaleMode.FIXED
    )


def locate_phantom(
    ctx: WorkflowContext, plan: Plan, cameras: dict[str, DLTCamera] | None = None
) -> PhantomFix:
    """Grab, match, name by the plan's pattern, intersect and fit (see the module notes).

    Raises
    ------
    PhantomNotFound
        Fewer than four reference targets named in two cameras.
    """
    cameras = cameras if cameras is not None else ctx.calibrated_cameras()
    frames = ctx.grab()
    captures = {
        n: capture(frames[n], ctx.slot(name=n).pixel, ctx.threshold(n), ctx.settings.target_size_px)
        for n in cameras
    }
    cfg = ctx.settings
    settings = MatchSettings(
        epipolar_gate_mm=cfg.epipolar_gate_mm,
        volume_centre_mm=(0.0, 0.0, 0.0),
        volume_radius_mm=cfg.volume_radius_mm,
    )
    matched = match_targets(
        list(cameras.values()), [captures[n].image_mm for n in cameras], settings
    )
    if not matched.points:
        raise PhantomNotFound("no phantom target was matched between the cameras (§4.3.2)")
    named = name_by_pattern(matched.xyz, plan.reference_ids, plan.references_scan)
    if not named.ok:
        raise PhantomNotFound(f"the phantom's targets could not be named: {named.reason}")
    by_id = {target: matched.points[point] for point, target in named.pairs}
    ids = tuple(i for i in plan.reference_ids if i in by_id)
    obs = np.full((len(cameras), len(ids), 2), np.nan)
    for c, name in enumerate(cameras):
        for k, i in enumerate(ids):
            d = by_id[i].detections[c]
            if d is not None:
                obs[c, k] = captures[name].image_mm[d]
    return _finish(plan, cameras, ids, obs, captures_thresholds(captures), frames)


def captures_thresholds(captures: dict[str, Capture]) -> dict[str, int]:
    """The threshold each capture used."""
    return {n: int(c.threshold) for n, c in captures.items()}


def _finish(
    plan: Plan,
    cameras: dict[str, DLTCamera],
    ids: tuple[str, ...],
    obs: FloatArray,
    thresholds: dict[str, int],
    frames: dict[str, Frame],
) -> PhantomFix:
    result = intersect(list(cameras.values()), obs)
    ok = result.intersected
    named = tuple(i for i, good in zip(ids, ok, strict=True) if good)
    if len(named) < _MIN_TARGETS:
        raise PhantomNotFound(
            f"only {len(named)} phantom targets were seen by two cameras; {_MIN_TARGETS} needed"
        )
    points = result.points[ok]
    stamp = float(next(iter(frames.values())).timestamp_s)
    seen = ~np.isnan(obs[..., 0])[:, ok]
    return PhantomFix(named, points, _fit(plan, named, points), thresholds, stamp, seen)


def track(
    ctx: WorkflowContext,
    plan: Plan,
    cameras: dict[str, DLTCamera],
    previous: PhantomFix,
    gate_px: float | None = None,
) -> PhantomFix:
    """Grab and name the targets near where ``previous`` saw them (§8.4.5), then fit."""
    frames = ctx.grab()
    ids = previous.ids
    obs = np.full((len(cameras), len(ids), 2), np.nan)
    gate = ctx.settings.reference_gate_px if gate_px is None else gate_px
    thresholds = {}
    for c, (name, camera) in enumerate(cameras.items()):
        slot = ctx.slot(name=name)
        found = capture(
            frames[name], slot.pixel, previous.thresholds[name], ctx.settings.target_size_px
        )
        thresholds[name] = int(found.threshold)
        predicted = slot.pixel.to_pixel(camera.project(previous.points_beam_mm))
        named = identify_by_prediction(found.pixel, predicted, ids, gate_px=gate)
        column = {i: k for k, i in enumerate(ids)}
        for a in named.assignments:
            obs[c, column[a.target_id]] = found.image_mm[a.detection]
    return _finish(plan, cameras, ids, obs, thresholds, frames)
