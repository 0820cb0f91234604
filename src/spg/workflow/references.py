"""Identifying the patient's reference targets in the images (§8.4.1, beyond the thesis).

The thesis names the reference targets by hand: "the found targets need to be manually
identified, as expected target positions cannot be assumed" (§8.4.1).  SPG offers both:

* **by the operator** — a naming per camera, ``{camera: {detection index: plan id}}``;
* **automatically** — first the correspondence between the cameras by the geometric matching of
  §4.3.2 (:func:`spg.identify.matching.match_targets`: epipolar gating, three rays before two,
  two-ray matches only when unambiguous), then the names by the pattern of inter-target
  distances in the plan (:func:`spg.identify.pattern.name_by_pattern`, confirmed by a proper
  similarity so that mirror namings lose).

Either way the result is a proposal (:class:`ReferenceIdentification`) that the operator must
confirm before positioning uses it; the similarity transform of the first iteration then checks
it again (§8.4.2).
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from spg.errors import InputError
from spg.geometry.intersection import intersect
from spg.geometry.validate import FloatArray
from spg.identify.matching import MatchSettings, match_targets
from spg.identify.pattern import PatternMatch, name_by_pattern
from spg.room.plan import Plan
from spg.workflow._capture import Capture, capture
from spg.workflow.context import SceneKind, WorkflowContext
from spg.workflow.session import Stage

__all__ = ["IdentificationMode", "ReferenceIdentification", "identify_references"]

OperatorNaming = Mapping[str, Mapping[int, str]]


class IdentificationMode(enum.Enum):
    """Who named the reference targets."""

    OPERATOR = "operator"
    AUTOMATIC = "automatic"


@dataclass(frozen=True)
class ReferenceIdentification:
    """The reference targets named in every camera's image, awaiting confirmation.

    Attributes
    ----------
    mode : IdentificationMode
    cameras : tuple of str
        Camera names, the order of the first axis of :attr:`image_mm`.
    ids : tuple of str
        The plan's reference ids that were named, in plan order.
    detections : dict of str to tuple of (int or None)
        Per camera, the detection named after each of :attr:`ids` (None: not seen there).
    image_mm : (C, N, 2) ndarray
        Their image coordinates, mm; NaN where not seen.
    points_beam_mm : (N, 3) ndarray
        Their provisional intersection, beam mm (NaN where fewer than two rays).
    captures : dict of str to Capture
        The searched images.
    missing : tuple of str
        Plan reference targets nobody named.
    unnamed : dict of str to tuple of int
        Per camera, detections that were not named (reflections, other targets).
    reason : str
        Why the automatic naming failed, if it did (empty otherwise).
    pattern : PatternMatch or None
        The automatic naming's evidence.
    confirmed : bool
        Whether the operator has confirmed it.
    """

    mode: IdentificationMode
    cameras: tuple[str, ...]
    ids: tuple[str, ...]
    detections: dict[str, tuple[int | None, ...]]
    image_mm: FloatArray
    points_beam_mm: FloatArray
    captures: dict[str, Capture]
    missing: tuple[str, ...]
    unnamed: dict[str, tuple[int, ...]]
    reason: str = ""
    pattern: PatternMatch | None = None
    confirmed: bool = False

    @property
    def ok(self) -> bool:
        """True when a naming was found (it may still be wrong: the transform checks it)."""
        return not self.reason and len(self.ids) > 0

    def confirm(self) -> ReferenceIdentification:
        """The operator's confirmation (§8.4.1).

        Raises
        ------
        InputError
            When there is nothing to confirm (the automatic naming failed).
        """
        if not self.ok:
            raise InputError(
                f"there is no naming to confirm: {self.reason or 'no target was named'}",
                field="identification",
            )
        return replace(self, confirmed=True)

    def pixel(self, camera: str) -> FloatArray:
        """``(N, 2)`` pixel positions of the named targets in ``camera`` (NaN where unseen)."""
        found = self.captures[camera].pixel
        out = np.full((len(self.ids), 2), np.nan)
        for k, d in enumerate(self.detections[camera]):
            if d is not None:
                out[k] = found[d]
        return out


def _operator_naming(
    ctx: WorkflowContext, plan: Plan, captures: dict[str, Capture], naming: OperatorNaming
) -> tuple[tuple[str, ...], dict[str, tuple[int | None, ...]]]:
    refs = set(plan.reference_ids)
    unknown_cameras = sorted(set(naming) - set(captures))
    if unknown_cameras:
        raise InputError(
            f"no camera {', '.join(unknown_cameras)}; cameras: {', '.join(captures)}",
            field="operator_ids",
        )
    per_id: dict[str, dict[str, int]] = {}
    for camera, names in naming.items():
        n = len(captures[camera].pixel)
        seen: dict[str, int] = {}
        for detection, target in names.items():
            if not 0 <= int(detection) < n:
                raise InputError(
                    f"camera {camera} has no detection {detection} (it has {n})",
                    field="operator_ids",
                )
            if target not in refs:
                raise InputError(
                    f"{target!r} is not a reference target of the plan "
                    f"({', '.join(plan.reference_ids)})",
                    field="operator_ids",
                )
            if target in seen:
                raise InputError(
                    f"camera {camera}: {target} is given to detections {seen[target]} and "
                    f"{detection}",
                    field="operator_ids",
                )
            seen[target] = int(detection)
            per_id.setdefault(target, {})[camera] = int(detection)
    ids = tuple(i for i in plan.reference_ids if i in per_id)
    detections = {camera: tuple(per_id[i].get(camera) for i in ids) for camera in ctx.camera_names}
    return ids, detections


def _automatic_naming(
    ctx: WorkflowContext, plan: Plan, captures: dict[str, Capture]
) -> tuple[tuple[str, ...], dict[str, tuple[int | None, ...]], PatternMatch | None, str]:
    cameras = ctx.calibrated_cameras()
    cfg = ctx.settings
    settings = MatchSettings(
        epipolar_gate_mm=cfg.epipolar_gate_mm,
        volume_centre_mm=(0.0, 0.0, 0.0),
        volume_radius_mm=cfg.volume_radius_mm,
    )
    matched = match_targets(
        list(cameras.values()), [captures[n].image_mm for n in cameras], settings
    )
    empty: dict[str, tuple[int | None, ...]] = {n: () for n in cameras}
    if not matched.points:
        return (), empty, None, "no target was matched between the cameras (§4.3.2)"
    named = name_by_pattern(matched.xyz, plan.reference_ids, plan.references_scan)
    if not named.ok:
        return (), empty, named, f"the reference targets could not be named: {named.reason}"
    by_id = {target: matched.points[point] for point, target in named.pairs}
    ids = tuple(i for i in plan.reference_ids if i in by_id)
    detections = {
        name: tuple(by_id[i].detections[c] for i in ids) for c, name in enumerate(cameras)
    }
    return ids, detections, named, ""


def identify_references(
    ctx: WorkflowContext,
    plan: Plan,
    *,
    operator_ids: OperatorNaming | None = None,
) -> ReferenceIdentification:
    """Search the images and name the patient's reference targets (§8.4.1).

    Parameters
    ----------
    ctx : WorkflowContext
    plan : Plan
        The patient's plan (reference ids and scan coordinates).
    operator_ids : mapping, optional
        The operator's naming ``{camera: {detection index: plan id}}`` (detection indices as in
        a previous proposal's :attr:`~ReferenceIdentification.captures`); without it the
        targets are named automatically.

    Returns
    -------
    ReferenceIdentification
        Unconfirmed; show it to the operator and :meth:`~ReferenceIdentification.confirm` it.

    Raises
    ------
    StageRefused
        Without a passed system check for the current calibrations.
    InputError
        An operator naming with an unknown camera, detection or id.
    """
    ctx.session.require(Stage.POSITIONING)
    cameras = ctx.calibrated_cameras()
    ctx.setup.prepare(SceneKind.TREATMENT)
    frames = ctx.grab()
    captures = {
        n: capture(frames[n], ctx.slot(name=n).pixel, ctx.threshold(n), ctx.settings.target_size_px)
        for n in cameras
    }
    pattern: PatternMatch | None = None
    reason = ""
    if operator_ids is not None:
        mode = IdentificationMode.OPERATOR
        ids, detections = _operator_naming(ctx, plan, captures, operator_ids)
    else:
        mode = IdentificationMode.AUTOMATIC
        ids, detections, pattern, reason = _automatic_naming(ctx, plan, captures)
        kept = {n: ctx.threshold(n) for n in cameras}
        if reason and any(t is not None for t in kept.values()):
            # The thresholds the calibrations kept were chosen on the control frame; a head
            # turned away from a camera (a patient already aligned, §8.4.5) can show its
            # targets dimmer than that.  Search again with each image's own threshold.
            retry = {
                n: capture(frames[n], ctx.slot(name=n).pixel, None, ctx.settings.target_size_px)
                for n in cameras
            }
            second = _automatic_naming(ctx, plan, retry)
            if not second[3]:
                captures = retry
                ids, detections, pattern, reason = second
    obs = np.full((len(cameras), len(ids), 2), np.nan)
    for c, name in enumerate(cameras):
        for k, d in enumerate(detections[name]):
            if d is not None:
                obs[c, k] = captures[name].image_mm[d]
    points = np.full((len(ids), 3), np.nan)
    if ids:
        points = intersect(list(cameras.values()), obs).points
    unnamed = {
        name: tuple(i for i in range(len(captures[name].pixel)) if i not in set(detections[name]))
        for name in cameras
    }
    return ReferenceIdentification(
        mode=mode,
        cameras=tuple(cameras),
        ids=ids,
        detections=detections,
        image_mm=obs,
        points_beam_mm=points,
        captures=captures,
        missing=tuple(i for i in plan.reference_ids if i not in ids),
        unnamed=unnamed,
        reason=reason,
        pattern=pattern,
    )
