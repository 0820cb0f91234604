"""The operator's sentences for what the monitoring loop found (built off the timed path).

Displacements are printed with enough decimals to show that they exceed the tolerance (never
"moved 2.00 mm (tolerance 2 mm)" for 2.001 mm, :func:`beyond`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from spg.workflow.monitoring.types import Fault

if TYPE_CHECKING:
    from spg.imaging.window_mass import WindowMass
    from spg.workflow.monitoring.setup import PreparedMonitoring

__all__ = [
    "beyond",
    "inconsistency",
    "mass_change",
    "moved",
    "stamp_not_after",
    "window_fault",
]


def window_fault(fault: Fault, target: str, camera: str) -> str:
    """An empty window (TARGET_ABSENT) or weight on its border (TARGET_AT_EDGE)."""
    where = f"target {target} in camera {camera}"
    if fault is Fault.TARGET_ABSENT:
        return f"{where}: no target in its window (moved beyond the tolerance, or no light)"
    return f"{where}: the target reaches its window's border (it is leaving the window)"


def moved(fault: Fault, target: str, value_mm: float, tolerance_mm: float) -> str:
    """A target, the tumour or the entry point beyond the tolerance."""
    mm = beyond(value_mm, tolerance_mm)
    if fault is Fault.TARGET_MOVED:
        return (
            f"target {target} moved {mm} mm from its desired position "
            f"(tolerance {tolerance_mm:g} mm)"
        )
    what = "tumour" if fault is Fault.TUMOUR_MOVED else "entry"
    return f"the {what} point moved {mm} mm (tolerance {tolerance_mm:g} mm)"


def inconsistency(
    prepared: PreparedMonitoring, camera_names: Sequence[str], floor_px: float
) -> str:
    """RAY_INCONSISTENT: which target, which camera, by how much (pixels), against which gate."""
    consistency = prepared.consistency
    n, slot, change_mm, gate_mm = consistency.worst()
    ray = int(prepared.targets.ray_slots[n, slot])
    camera = camera_names[prepared.centring.rays[ray].camera]
    px = float(prepared.pixel_mm[ray])
    sigma_px = float(consistency.sigma_mm[n, slot]) / px
    return (
        f"target {prepared.monitored_ids[n]} in camera {camera}: its ray no longer agrees "
        f"with the other cameras (residual changed by {change_mm / px:.2f} px from the "
        f"baseline; gate {gate_mm / px:.2f} px = max({consistency.gate_sigma:g} × noise "
        f"{sigma_px:.3f} px, floor {floor_px:g} px)): a partial occlusion, a reflection in its "
        "window or a moved camera"
    )


def mass_change(prepared: PreparedMonitoring, camera_names: Sequence[str], mass: WindowMass) -> str:
    """RAY_INCONSISTENT by a window's mass: which target, which camera, by how much, the gate."""
    ray, change, gate = mass.worst(prepared.centring.sums[:, 0])
    window = prepared.centring.rays[ray]
    n = int(np.flatnonzero((prepared.targets.ray_slots == ray).any(axis=1))[0])
    sigma = float(mass.sigma[ray]) / float(mass.mean[ray])
    return (
        f"target {prepared.monitored_ids[n]} in camera {camera_names[window.camera]}: its "
        f"window's brightness changed by {100 * change:+.0f} % from the baseline (gate "
        f"±{100 * gate:.0f} % = max({mass.gate_sigma:g} × noise {100 * sigma:.1f} %, floor "
        f"{100 * mass.floor:g} %)): a reflection or a partial occlusion in its window"
    )


def stamp_not_after(number: int, last: int | None, stamp: float, previous: float) -> str:
    """The reason for a capture time that is not later than the previous frame's."""
    if stamp == previous:
        return (
            f"frame {number} has the capture time of frame {last} ({stamp:.3f} s): the capture "
            "clock stopped"
        )
    return (
        f"frame {number} was captured {1e3 * (previous - stamp):.1f} ms before frame {last}: "
        "its capture time went back (a stale frame, or the capture clock was set back)"
    )


def beyond(value_mm: float, tolerance_mm: float) -> str:
    """``value_mm`` with 2 decimals, or as many more (up to 6) as show it is past the tolerance.

    >>> beyond(2.0004, 2.0), beyond(2.5, 2.0)
    ('2.0004', '2.50')
    """
    for digits in range(2, 7):
        text = f"{value_mm:.{digits}f}"
        if not value_mm > tolerance_mm or float(text) > tolerance_mm:
            return text
    return f"{value_mm:.6f}+"  # past the tolerance by less than a nanometre
