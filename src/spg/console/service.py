"""The console's stages: the same workflow functions as the command line, one operator click at
a time (thesis chapter 8; docs/CONSOLE.md).

:class:`ConsoleStages` keeps what a browser needs between clicks — the captured calibration
images with their proposed identification, the reference naming being edited, the positioning
run and its pending chair move — and calls :mod:`spg.workflow` for every step:
:func:`~spg.workflow.calibration.preview_calibration`, :func:`~spg.workflow.calibration.
capture_control`, :func:`~spg.workflow.calibration.calibrate_from_capture`,
:func:`~spg.workflow.calibration_check.check_calibrations`, :func:`~spg.workflow.system_check.
run_system_check`, :func:`~spg.workflow.references.identify_references` and
:func:`~spg.workflow.positioning.position_patient`.  A refusal is the workflow's own
:class:`~spg.errors.StageRefused`, so the console shows the command line's message.

Beyond the command line, the console asks for a physicist's "Accept calibration" before the
system check (the acceptance is an operator action in the records, found again on restart), and
every chair move of positioning waits for the therapist's "Move chair" (:class:`ConfirmingChair`).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from spg.console import views
from spg.devices.protocols import Chair, ChairMoveResult
from spg.errors import DeviceFault, InputError, SPGError, StageRefused
from spg.formats.plan import Plan
from spg.geometry.motion import PatientMotion
from spg.identify.predicted import PredictedIdentification
from spg.workflow.calibration import (
    CalibrationCapture,
    CalibrationCheck,
    CameraCalibration,
    calibrate_from_capture,
    capture_control,
    check_calibrations,
    preview_calibration,
)
from spg.workflow.context import WorkflowContext
from spg.workflow.positioning import PositioningIteration, PositioningResult, position_patient
from spg.workflow.qa_gate import require_daily_qa
from spg.workflow.references import ReferenceIdentification, identify_references
from spg.workflow.session import Stage
from spg.workflow.system_check import SystemCheck, run_system_check

__all__ = ["ACCEPTED", "ConfirmingChair", "ConsoleStages", "PendingMove"]

#: The operator action that records a physicist's acceptance of the current calibrations.
ACCEPTED = "calibration: accepted by physicist"


@dataclass(frozen=True)
class PendingMove:
    """A chair move waiting for the therapist's "Move chair" (§8.4.4).

    Attributes
    ----------
    number : int
        The move's number in this positioning run.
    motion : PatientMotion
        The patient motion the chair would make (beam frame).
    current_axes : dict
        The chair's axis readings now (mm, degrees).
    """

    number: int
    motion: PatientMotion
    current_axes: dict[str, float]


class ConfirmingChair:
    """A :class:`~spg.devices.protocols.Chair` whose moves wait for the operator's decision.

    Every :meth:`move` publishes a :class:`PendingMove` and waits until :meth:`decide` is
    called: confirmed, the move is made; refused (or the console closing), it raises
    :class:`~spg.errors.DeviceFault` and the workflow records the positioning run as aborted.
    The other commands pass through (the system check's drive to zero is started by the
    "System check" click itself).
    """

    def __init__(self, inner: Chair, on_move: Callable[[PendingMove, str], None]) -> None:
        self.inner = inner
        self.on_move = on_move
        self.pending: PendingMove | None = None
        self._decided = threading.Event()
        self._confirmed = False
        self._by = ""
        self._moves = 0

    def move(self, motion: PatientMotion) -> ChairMoveResult:
        """Wait for the operator, then move (see the class notes)."""
        self._moves += 1
        axes = self.inner.position()
        self._decided.clear()
        self.pending = PendingMove(
            self._moves,
            motion,
            {
                "x_mm": axes.x_mm,
                "y_mm": axes.y_mm,
                "z_mm": axes.z_mm,
                "rotation_deg": axes.rotation_deg,
                "backrest_deg": axes.backrest_deg,
                "roll_deg": axes.roll_deg,
            },
        )
        self._decided.wait()
        pending, self.pending = self.pending, None
        if not self._confirmed or pending is None:
            raise DeviceFault(f"chair move {self._moves} was not confirmed by the operator")
        self.on_move(pending, self._by)
        return self.inner.move(motion)

    def decide(self, confirmed: bool, by: str) -> None:
        """The operator's answer to the pending move."""
        if self.pending is None:
            raise StageRefused("no chair move is waiting for confirmation")
        self._confirmed = bool(confirmed)
        self._by = by
        self._decided.set()

    def release(self) -> None:
        """Refuse any pending move (the console is closing)."""
        self._confirmed = False
        self._decided.set()

    def move_to_zero(self) -> ChairMoveResult:
        """Drive to zero (the system check)."""
        return self.inner.move_to_zero()

    def position(self) -> Any:
        """The axis readings."""
        return self.inner.position()

    def status(self) -> Any:
        """The chair's status."""
        return self.inner.status()

    def stop(self) -> None:
        """Emergency stop."""
        self.inner.stop()

    def reset(self) -> None:
        """Clear an emergency stop."""
        self.inner.reset()

    def close(self) -> None:
        """Release the pending move and the link."""
        self.release()
        self.inner.close()


class ConsoleStages:
    """Calibration, system check and positioning for the console (see the module notes).

    Parameters
    ----------
    ctx : WorkflowContext
        Its ``chair`` is replaced by a :class:`ConfirmingChair`.
    plans : dict of str to Plan
        The plans the operator may choose, by a key shown in the console.
    """

    def __init__(self, ctx: WorkflowContext, plans: dict[str, Plan]) -> None:
        self.ctx = ctx
        self.plans = dict(plans)
        self.chair = ConfirmingChair(ctx.chair, self._moved)
        ctx.chair = self.chair
        self.captures: dict[str, CalibrationCapture] = {}
        self.edited: dict[str, PredictedIdentification] = {}
        self.calibrations: tuple[CameraCalibration, ...] = ()
        self.check: CalibrationCheck | None = None
        self.system: SystemCheck | None = None
        self.plan_key: str | None = None
        self.identification: ReferenceIdentification | None = None
        self.naming: dict[str, dict[int, str]] = {}
        self.naming_edited = False
        self.iterations: list[PositioningIteration] = []
        self.positioned: PositioningResult | None = None
        self.positioning_error = ""
        self.positioning_thread: threading.Thread | None = None

    # ------------------------------------------------------------------ acceptance
    def accepted(self) -> bool:
        """Whether a physicist accepted exactly the current calibrations."""
        current = sorted(self.ctx.session.current)
        if not current or self.ctx.session.missing_cameras():
            return False
        for action in reversed(self.ctx.store.operator_actions()):
            if action.action == ACCEPTED:
                return sorted(action.detail.get("calibration_ids", [])) == current
        return False

    def accept(self, by: str) -> None:
        """Record the physicist's acceptance of the current calibrations.

        Raises
        ------
        StageRefused
            Without accepted calibrations of every camera and a passed calibration check.
        """
        session = self.ctx.session
        missing = session.missing_cameras()
        if missing:
            raise StageRefused(
                f"acceptance needs an accepted calibration of camera(s) {', '.join(missing)}"
            )
        if session.calibration_check != session.current:
            raise StageRefused(
                "acceptance needs a passed calibration check for calibrations "
                + ", ".join(str(i) for i in sorted(session.current))
            )
        self.ctx.store.record_operator_action(
            operator=by, action=ACCEPTED, detail={"calibration_ids": sorted(session.current)}
        )

    # ------------------------------------------------------------------ calibration
    def capture_calibration(self) -> None:
        """Capture every camera at its station and propose the identification (§8.1.2-8.1.4)."""
        captures = {}
        for slot in self.ctx.cameras:
            preview = preview_calibration(self.ctx, slot.channel, slot.station)
            captures[slot.name] = capture_control(self.ctx, preview)
        self.captures = captures
        self.edited = {n: c.identification for n, c in captures.items()}
        self.calibrations, self.check = (), None

    def _ident(self, camera: str) -> PredictedIdentification:
        if camera not in self.edited:
            raise StageRefused("press Calibrate first: there is no captured image to identify")
        return self.edited[camera]

    def rename(self, camera: str, detection: int, target: str) -> None:
        """Name detection ``detection`` of ``camera`` (§8.1.4: "manually enters the number")."""
        self.edited[camera] = self._ident(camera).rename(detection, target)

    def not_a_target(self, camera: str, detection: int) -> None:
        """Eliminate a detection that is no target (§8.1.4)."""
        self.edited[camera] = self._ident(camera).eliminate(detection)

    def compute_calibration(self) -> None:
        """Calibrate every captured camera from its confirmed naming, then check (§8.1.5, §9.1)."""
        if not self.captures:
            raise StageRefused("press Calibrate first: there is no captured image to calibrate")
        done = tuple(
            calibrate_from_capture(self.ctx, self.captures[n], self.edited[n].confirm())
            for n in self.ctx.camera_names
        )
        self.calibrations = done
        self.check = check_calibrations(self.ctx) if all(c.accepted for c in done) else None
        self.captures = {}

    # ------------------------------------------------------------------ system check
    def system_check(self) -> SystemCheck:
        """The system check (§8.3), after the physicist's acceptance."""
        self.ctx.session.require(Stage.SYSTEM_CHECK)
        if not self.accepted():
            ids = ", ".join(str(i) for i in sorted(self.ctx.session.current))
            raise StageRefused(
                f"system check needs a physicist to accept calibrations {ids} (Accept calibration)"
            )
        self.system = run_system_check(self.ctx)
        return self.system

    # ------------------------------------------------------------------ positioning
    def plan(self) -> Plan:
        """The chosen plan."""
        if self.plan_key is None:
            raise StageRefused("choose the patient's plan first")
        return self.plans[self.plan_key]

    def identify(self, plan_key: str) -> None:
        """Choose the plan and propose the naming of the reference targets (§8.4.1)."""
        if plan_key not in self.plans:
            known = ", ".join(self.plans) or "none"
            raise InputError(f"no plan {plan_key!r} (plans: {known})", field="plan")
        self._positioning_idle()
        self.plan_key = plan_key
        ident = identify_references(self.ctx, self.plans[plan_key])
        self.identification = ident
        self.naming = {
            cam: {
                d: t for d, t in zip(ident.detections[cam], ident.ids, strict=True) if d is not None
            }
            for cam in ident.cameras
        }
        self.naming_edited = False
        self.positioned, self.iterations, self.positioning_error = None, [], ""

    def name_reference(self, camera: str, detection: int, target: str | None) -> dict[str, Any]:
        """The operator names (or, with None, un-names) a detection; returns the edit."""
        ident = self.identification
        if ident is None:
            raise StageRefused("choose the plan first: there is no image to name targets in")
        if camera not in ident.captures:
            raise InputError(f"no camera {camera!r}", field="camera")
        n = len(ident.captures[camera].pixel)
        if not 0 <= detection < n:
            raise InputError(f"camera {camera} has no detection {detection} (it has {n})")
        names = self.naming.setdefault(camera, {})
        previous = names.get(detection)
        if target:
            if target not in self.plan().reference_ids:
                refs = ", ".join(self.plan().reference_ids)
                raise InputError(f"{target!r} is not a reference target of the plan ({refs})")
            for d, t in list(names.items()):
                if t == target and d != detection:
                    del names[d]
            names[detection] = target
        else:
            names.pop(detection, None)
        self.naming_edited = True
        return {"camera": camera, "detection": detection, "target": target, "previous": previous}

    def start_positioning(self, entry: str | None, on_done: Callable[[], None]) -> None:
        """Confirm the naming and position the patient on a thread (§8.4.2-8.4.5).

        With the proposal unchanged it is confirmed as it is; an edited naming is the operator's
        (the command line's ``--name``), re-identified from a new capture.
        """
        if self.identification is None:
            raise StageRefused("choose the plan first")
        self._positioning_idle()
        plan = self.plan()
        self.ctx.session.require(Stage.POSITIONING)
        require_daily_qa(self.ctx, "positioning")  # at once, not after the capture
        if self.naming_edited:
            ident = identify_references(self.ctx, plan, operator_ids=self.naming).confirm()
        else:
            ident = self.identification.confirm()
        self.iterations, self.positioned, self.positioning_error = [], None, ""

        def run() -> None:
            try:
                self.positioned = position_patient(
                    self.ctx, plan, ident, entry_id=entry, progress=self.iterations.append
                )
            except SPGError as exc:
                self.positioning_error = str(exc)
            finally:
                on_done()

        self.positioning_thread = threading.Thread(target=run, name="spg-positioning", daemon=True)
        self.positioning_thread.start()

    def positioning_running(self) -> bool:
        """Whether a positioning run is in progress."""
        t = self.positioning_thread
        return t is not None and t.is_alive()

    def _positioning_idle(self) -> None:
        if self.positioning_running():
            raise StageRefused("positioning is in progress: confirm or refuse the chair move")

    def _moved(self, pending: PendingMove, by: str) -> None:
        m = pending.motion
        self.ctx.store.record_operator_action(
            operator=by,
            action="positioning: chair move confirmed",
            detail={
                "move": pending.number,
                "translation_mm": [float(v) for v in m.translation],
                "alpha_deg": math.degrees(m.alpha),
                "beta_deg": math.degrees(m.beta),
            },
        )

    # ------------------------------------------------------------------ views
    def calibration_view(self) -> dict[str, Any]:
        """The calibration screen's data (:func:`spg.console.views.calibration_view`)."""
        return views.calibration_view(self)

    def system_view(self) -> dict[str, Any] | None:
        """The system check's result, None before one ran in this console."""
        return views.system_view(self)

    def positioning_view(self) -> dict[str, Any]:
        """The positioning screen's data (:func:`spg.console.views.positioning_view`)."""
        return views.positioning_view(self)
