"""What a room may offer monitoring beyond its devices: injected capabilities, not ``isinstance``.

A simulated room knows where the patient truly is and can make the simulated patient breathe
and move; a real room knows neither.  The monitoring stage
(:func:`~spg.workflow.monitoring.stage.run_monitor_stage`) receives a :class:`MonitoringAids`
from the room (``room.monitoring_aids()``) and uses whichever capability is there:

* :class:`TruthObserver` — the true displacement of the reference, per frame (the summary's
  ``movement_frame`` and false holds), and the true target diameters;
* :class:`PatientMotionDriver` — sets the patient's motion for the run (:class:`SimulatedPatient`)
  and stops it afterwards.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from spg.geometry.validate import FloatArray
from spg.workflow.monitoring.types import TruthSource

__all__ = ["MonitoringAids", "PatientMotionDriver", "SimulatedPatient", "TruthObserver"]


@dataclass(frozen=True)
class SimulatedPatient:
    """How the simulated patient moves during monitoring (a real room has no use for it).

    Parameters
    ----------
    sway_mm : float
        Amplitude of the breathing sway, mm.
    movement_after_s : float, optional
        A sudden movement this long after monitoring started, s.
    movement_mm : float
        Its size, mm (a translation along a seeded random direction).
    seed : int
    """

    sway_mm: float = 0.2
    movement_after_s: float | None = None
    movement_mm: float = 3.0
    seed: int = 0


class TruthObserver(Protocol):
    """A room that knows the patient's true pose (a simulator)."""

    def monitoring_truth(self, reference_ids: Sequence[str], entry_id: str) -> TruthSource:
        """The truth source of a run monitoring these reference targets and this entry point.

        Its rows are the targets (in ``reference_ids`` order), the tumour and the entry point;
        the displacements are from where they truly are now (the end of positioning), mm.
        """
        ...

    def target_diameters_mm(self, reference_ids: Sequence[str]) -> FloatArray:
        """``(K,)`` true diameters of these reference targets, mm."""
        ...


class PatientMotionDriver(Protocol):
    """A room whose patient can be made to move (a simulator)."""

    def set_patient_motion(self, motion: SimulatedPatient | None) -> None:
        """Start this motion (from now) or, with None, stop moving the patient."""
        ...


@dataclass(frozen=True)
class MonitoringAids:
    """What the room offers monitoring; a real room gives only its frame interval.

    Attributes
    ----------
    frame_interval_s : float or None
        The cameras' frame interval (the slowest camera), s; None if unknown.
    truth : TruthObserver or None
    patient_motion : PatientMotionDriver or None
    """

    frame_interval_s: float | None = None
    truth: TruthObserver | None = None
    patient_motion: PatientMotionDriver | None = None
