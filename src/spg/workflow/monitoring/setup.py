"""What monitoring prepares before the first frame (§8.5): the windows (Fig. 8.5), the
centring of all of them, each target's linearised intersection and the point transfer for the
tumour and entry points.  Nothing here runs per frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from spg.errors import InputError
from spg.geometry.camera import ProjectiveCamera
from spg.geometry.monitoring import LinearisedIntersections, PointTransfer, RayConsistency
from spg.geometry.windows import WindowLayout, plan_windows
from spg.imaging.window_centring import WindowCentring
from spg.workflow.monitoring.types import MonitoringReference, MonitoringSettings, ids_of

__all__ = ["PreparedMonitoring", "prepare_monitoring"]


class PreparedMonitoring:
    """Everything computed once before the first frame: windows, centring, solvers, buffers.

    Raises
    ------
    InputError
        Fewer than 2 cameras, a visibility mask of the wrong size, or fewer than 3 targets with
        trusted windows in 2 cameras (the message lists why each target was left out).
    """

    def __init__(
        self,
        cameras: Sequence[ProjectiveCamera],
        camera_names: Sequence[str],
        reference: MonitoringReference,
        thresholds: Sequence[int],
        settings: MonitoringSettings,
    ) -> None:
        C = len(cameras)
        if C < 2:
            raise InputError(f"monitoring needs at least 2 cameras, got {C}", field="cameras")
        if reference.seen is not None and reference.seen.shape[0] != C:
            raise InputError(
                f"reference.seen has {reference.seen.shape[0]} rows for {C} cameras", field="seen"
            )
        self.camera_names = tuple(camera_names)
        self.layout: WindowLayout = plan_windows(
            cameras,
            self.camera_names,
            reference.targets_beam_mm,
            np.asarray(reference.diameters_mm),
            settings.tolerance_mm,
            seen=reference.seen,
            target_names=reference.target_ids,
            neighbours_mm=reference.neighbours_beam_mm,
            settings=settings.windows,
        )
        monitored = self.layout.monitored
        if len(monitored) < 3:
            excluded = "; ".join(
                f"{reference.target_ids[k]}: {why}" for k, why in self.layout.excluded
            )
            raise InputError(
                f"monitoring needs at least 3 reference targets with trusted windows in 2 "
                f"cameras, found {len(monitored)} ({excluded})",
                field="reference",
            )
        self.centring = WindowCentring(self.layout, thresholds, settings.polarity)
        self.targets = LinearisedIntersections(
            cameras, reference.targets_beam_mm, self.centring.rays, monitored
        )
        slots = self.targets.ray_slots
        R = len(self.centring.rays)
        # The gate's floor per ray slot in image mm: floor_px times the camera's pixel size.
        pixel_mm = np.array(
            [float(np.mean(self.layout.pixel_scales[r.camera])) for r in self.centring.rays] + [0.0]
        )
        self.consistency = RayConsistency(
            slots < R,
            settings.consistency_floor_px * pixel_mm[slots],
            settings.consistency_baseline_frames,
            settings.consistency_gate_sigma,
        )
        self.pixel_mm = pixel_mm
        self.transfer = PointTransfer(
            reference.targets_beam_mm[list(monitored)],
            np.vstack([reference.tumour_beam_mm, reference.entry_beam_mm]),
        )
        # The frame's centring, intersection and point transfer in one native call where the
        # library is loaded (spg.imaging.monitor_kernel), else numpy.
        self.native = self.centring.attach_native(self.targets, self.transfer)
        self.monitored_ids = ids_of(reference, monitored)
        K = len(reference.target_ids)
        # Rows of a truth vector (targets, tumour, entry) that this run monitors.
        self.truth_rows = np.array([*monitored, K, K + 1], dtype=np.intp)
        self.n_points = K + 2
        self.excluded = tuple((reference.target_ids[k], why) for k, why in self.layout.excluded)
        self.thresholds = tuple(int(t) for t in thresholds)

    def windows_px(self) -> dict[str, list[int]]:
        """Largest window per camera, ``[width, height]`` pixels."""
        out: dict[str, list[int]] = {}
        for ray in self.centring.rays:
            name = self.camera_names[ray.camera]
            w, h = (2 * int(v) + 1 for v in ray.half_px)
            old = out.get(name, [0, 0])
            out[name] = [max(old[0], w), max(old[1], h)]
        return out

    def record_settings(self, settings: MonitoringSettings) -> dict[str, Any]:
        """The run's settings for the record (JSON-ready)."""
        return {
            "tolerance_mm": settings.tolerance_mm,
            "windows_px": self.windows_px(),
            "flooding_px": settings.windows.flooding_px,
            "margin_px": settings.windows.margin_px,
            "thresholds": dict(zip(self.camera_names, self.thresholds, strict=True)),
            "excluded": {k: why for k, why in self.excluded},
            "frame_interval_s": settings.frame_interval_s,
            "beam_on_s": settings.beam_on_s,
            "max_frames": settings.max_frames,
            "consistency_baseline_frames": settings.consistency_baseline_frames,
            "consistency_gate_sigma": settings.consistency_gate_sigma,
            "consistency_floor_px": settings.consistency_floor_px,
            "frame_kernel": "native" if self.native else "numpy",
        }


def prepare_monitoring(
    cameras: Sequence[ProjectiveCamera],
    camera_names: Sequence[str],
    reference: MonitoringReference,
    thresholds: Sequence[int],
    settings: MonitoringSettings | None = None,
) -> WindowLayout:
    """The window layout monitoring would use (for a report, or to check before the beam).

    Raises the same errors as :func:`run_monitoring`'s set-up.
    """
    return PreparedMonitoring(
        cameras, camera_names, reference, thresholds, settings or MonitoringSettings()
    ).layout
