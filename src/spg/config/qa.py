"""The ``[qa]`` table of ``room.toml``: the tolerances and set-up of the QA programme.

Defaults and their sources are in docs/QA.md (AAPM TG-142, TG-147, TG-302, MPPG 9.a).  Parsed by
:func:`parse_qa` from the room configuration's table reader: an unknown key, a wrong type or a
value out of range is an error naming the file and the key (``qa.static_mm``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

__all__ = ["NOT_RUN", "QATolerances", "parse_qa", "qa_status"]

#: How the detail of a QA test that did not run begins (the operator declined one of its steps);
#: the records keep pass/fail, so this prefix is what tells "not run" from "failed".
NOT_RUN = "not run: "


def qa_status(passed: bool, detail: str) -> str:
    """``passed``, ``failed`` or ``not run`` (a stored result's detail says which)."""
    if passed:
        return "passed"
    return "not run" if detail.startswith(NOT_RUN) else "failed"


@dataclass(frozen=True)
class QATolerances:
    """Tolerances (mm, degrees, ms) and set-up of the QA tests (``[qa]``).

    Attributes
    ----------
    calibration_rmse_mm, calibration_worst_mm : float
        Daily calibration check: RMS and largest discrepancy of the re-intersected control
        targets from their survey.
    static_mm, static_deg : float
        Daily static localisation of the phantom: its hidden target's position and its
        orientation.
    interlock_ms : float
        Daily interlock test: a commanded hold must read back open within this.
    dynamic_rms_mm : float
        Monthly dynamic localisation: RMS of the tracked hidden target from the known trajectory.
    latency_ms : float
        Monthly beam-hold latency: the worst time from the true crossing to the relay opening.
    camera_drift_mm : float
        Monthly camera stability: a camera's exterior orientation against its accepted
        calibration, as a displacement at the isocentre.
    end_to_end_mm : float
        Annual end-to-end test: the hidden target's true distance from the isocentre after
        positioning.
    latency_speeds_mm_s : tuple of float
        Speeds the phantom crosses the tolerance at in the latency test.
    latency_repeats : int
        Crossings per speed.
    dynamic_move_mm : float
        Length of the dynamic test's translations (its rotations are a tenth of it, degrees).
    phantom_plan : str or None
        A configured room's QA phantom: its CT as a plan file (relative to room.toml), the hidden
        target as the plan's tumour.  Without it the phantom tests cannot run there.
    phantom_target_diameter_mm : float
        Diameter of the phantom's reference targets.
    chair_speed_mm_s, chair_speed_deg_s : float or None
        A real chair's axis speeds, for the dynamic test's known trajectory (the simulated
        chair's are its ``[chair]`` speeds).
    relay_watchdog_ms : float or None
        A real relay module's own watchdog time, as configured on the module: the annual
        check's SIGSTOP case requires the contact open within it (unknown: within
        :data:`~spg.workflow.qa.process_faults.UNKNOWN_WATCHDOG_S`, the time measured is reported).
    """

    calibration_rmse_mm: float = 0.5
    calibration_worst_mm: float = 1.0
    static_mm: float = 1.0
    static_deg: float = 0.5
    interlock_ms: float = 100.0
    dynamic_rms_mm: float = 1.0
    latency_ms: float = 100.0
    camera_drift_mm: float = 0.5
    end_to_end_mm: float = 1.0
    latency_speeds_mm_s: tuple[float, ...] = (10.0, 25.0)
    latency_repeats: int = 2
    dynamic_move_mm: float = 10.0
    phantom_plan: str | None = None
    phantom_target_diameter_mm: float = 10.0
    chair_speed_mm_s: float | None = None
    chair_speed_deg_s: float | None = None
    relay_watchdog_ms: float | None = None


class _Table(Protocol):
    """What :func:`parse_qa` needs of the configuration's table reader."""

    def number(self, name: str, default: float, lo: float, hi: float) -> float: ...

    def has(self, name: str) -> bool: ...

    def string(self, name: str, default: str | None = None) -> str: ...

    def integer(self, name: str, default: int, lo: int, hi: int) -> int: ...

    def numbers(
        self, name: str, default: tuple[float, ...], lo: float, hi: float
    ) -> list[float]: ...

    def done(self, context: str = "") -> None: ...


def parse_qa(t: _Table) -> QATolerances:
    """The ``[qa]`` table (every key optional; see :class:`QATolerances`)."""
    d = QATolerances()
    qa = QATolerances(
        calibration_rmse_mm=t.number("calibration_rmse_mm", d.calibration_rmse_mm, 0.001, 50.0),
        calibration_worst_mm=t.number("calibration_worst_mm", d.calibration_worst_mm, 0.001, 50.0),
        static_mm=t.number("static_mm", d.static_mm, 0.001, 50.0),
        static_deg=t.number("static_deg", d.static_deg, 0.001, 45.0),
        interlock_ms=t.number("interlock_ms", d.interlock_ms, 1.0, 10000.0),
        dynamic_rms_mm=t.number("dynamic_rms_mm", d.dynamic_rms_mm, 0.001, 50.0),
        latency_ms=t.number("latency_ms", d.latency_ms, 1.0, 10000.0),
        camera_drift_mm=t.number("camera_drift_mm", d.camera_drift_mm, 0.001, 50.0),
        end_to_end_mm=t.number("end_to_end_mm", d.end_to_end_mm, 0.001, 50.0),
        latency_speeds_mm_s=tuple(
            t.numbers("latency_speeds_mm_s", d.latency_speeds_mm_s, 0.1, 500.0)
        ),
        latency_repeats=t.integer("latency_repeats", d.latency_repeats, 1, 100),
        dynamic_move_mm=t.number("dynamic_move_mm", d.dynamic_move_mm, 1.0, 200.0),
        phantom_plan=t.string("phantom_plan") if t.has("phantom_plan") else None,
        phantom_target_diameter_mm=t.number(
            "phantom_target_diameter_mm", d.phantom_target_diameter_mm, 0.5, 100.0
        ),
        chair_speed_mm_s=(
            t.number("chair_speed_mm_s", 1.0, 0.1, 500.0) if t.has("chair_speed_mm_s") else None
        ),
        chair_speed_deg_s=(
            t.number("chair_speed_deg_s", 1.0, 0.01, 90.0) if t.has("chair_speed_deg_s") else None
        ),
        relay_watchdog_ms=(
            t.number("relay_watchdog_ms", 100.0, 1.0, 60000.0)
            if t.has("relay_watchdog_ms")
            else None
        ),
    )
    t.done("qa")
    return qa
