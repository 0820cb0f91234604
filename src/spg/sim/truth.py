"""The simulator's truth for the monitoring figures (``movement_frame``, false holds).

The monitoring loop never needs the truth; the demo, the tests and the benchmark pass a
:data:`~spg.workflow.monitoring.run.TruthSource` so that the summary can say in which frame the
patient *really* moved beyond the tolerance.  :class:`SimulatorTruth` is that source for the
simulated cameras: for the frame just grabbed it takes the head's true pose from the simulator
and returns the true displacement of each point of the reference (the reference targets, the
tumour and the entry point) from where it truly was when the reference was determined.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import InputError
from spg.geometry.frames import RigidTransform
from spg.geometry.validate import FloatArray, as_array
from spg.sim.cameras import SimulatedCameras

__all__ = ["SimulatorTruth"]


class SimulatorTruth:
    """True displacement of scan-frame points on the simulated head, per grabbed frame.

    Parameters
    ----------
    cameras : SimulatedCameras
        The simulator whose last grab is asked about.
    points_scan_mm : (K + 2, 3) array_like
        The reference's points in the scan frame, in its order (targets, tumour, entry), mm.
    reference_pose : RigidTransform
        The head's true ``beam_from_scan`` when the reference positions were determined (the
        end of positioning).
    """

    def __init__(
        self,
        cameras: SimulatedCameras,
        points_scan_mm: ArrayLike,
        reference_pose: RigidTransform,
    ) -> None:
        if (reference_pose.target, reference_pose.source) != ("beam", "scan"):
            raise InputError(f"expected beam_from_scan, got {reference_pose.name}")
        self._cameras = cameras
        self._points = as_array(points_scan_mm, (None, 3), "points_scan_mm").copy()
        self._reference = reference_pose.apply(self._points)

    def __call__(self, frame_number: int) -> FloatArray:
        """``(K + 2,)`` true displacements (mm) in the grab with this frame number."""
        grab = self._cameras.last
        if grab is None or grab.frame_number != frame_number:
            have = None if grab is None else grab.frame_number
            raise InputError(
                f"the simulator's last grab is frame {have}, not {frame_number}", field="frame"
            )
        now = grab.beam_from_scan.apply(self._points)
        out: FloatArray = np.sqrt(((now - self._reference) ** 2).sum(axis=1))
        return out
