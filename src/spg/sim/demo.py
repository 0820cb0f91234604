"""``spg demo``: the full simulated treatment, every stage of thesis chapter 8 in order.

1. Calibrate the three cameras of the simulated room (§8.1) — the first calibration of each
   station, predicted from its nominal geometry — and check the calibrations (§9.1).
2. Check the system at chair zero (§8.3).
3. Seat the patient at a random pose and position them through the chair protocol (the
   simulated controller served on a pseudo-terminal and driven by the serial driver), iterating
   until the tumour and entry point are aligned (§8.4).
4. Monitor with the beam on (§8.5) while the patient sways gently and, at a random moment,
   moves by more than the tolerance: the beam must go off within a frame.

Everything is recorded in a records database whose audit chain is verified at the end.  The
figures compare the simulator's *truth* with the goal: the tumour's true distance from the
isocentre and the true angle of the entry direction from the beam axis after positioning, and in
monitoring the first frame in which the patient truly moved beyond the tolerance.

The simulated CT locates the reference targets to ``ct_noise_mm`` per coordinate (default
0.1 mm); that error is the plan's and no positioning removes it, so it is part of the true
positioning error reported.
"""

from __future__ import annotations

import enum
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spg.config import RoomConfig, default_config
from spg.errors import InputError
from spg.formats.plan import write_plan
from spg.outputs import write_private_text
from spg.report import (
    calibration_check_report,
    calibration_report,
    monitoring_plot,
    residual_plot,
    system_check_report,
)
from spg.report.audit import AuditStatus
from spg.report.runs import monitoring_run_report, positioning_run_report
from spg.sim.patient_motion import PatientMotionModel, SuddenMovement
from spg.sim.room import ChairLink, SimulatedRoom
from spg.sim.truth import SimulatorTruth
from spg.store import AuditReport, RecordStore
from spg.workflow.calibration import (
    CalibrationCheck,
    CameraCalibration,
    calibrate_camera,
    check_calibrations,
)
from spg.workflow.context import WorkflowContext
from spg.workflow.monitoring.run import (
    MonitoringEnd,
    MonitoringSettings,
    MonitoringSummary,
    RealtimeSettings,
)
from spg.workflow.monitoring.stage import monitor_positioned
from spg.workflow.positioning import PositioningResult, position_patient
from spg.workflow.references import identify_references
from spg.workflow.system_check import SystemCheck, run_system_check

__all__ = [
    "SEED_FILE",
    "DemoResult",
    "DemoSettings",
    "DemoStage",
    "claim_directory",
    "run_demo",
    "write_reports",
]


class DemoStage(enum.Enum):
    """The demo's stages, for progress reports."""

    CALIBRATION = "calibrating the cameras"
    CALIBRATION_CHECK = "checking the calibrations"
    SYSTEM_CHECK = "checking the system"
    POSITIONING = "positioning the patient"
    MONITORING = "monitoring with the beam on"


#: ``progress(stage, done, total)``: ``done`` of ``total`` steps of ``stage`` are complete.
Progress = Callable[[DemoStage, int, int], None]


@dataclass(frozen=True)
class DemoSettings:
    """The simulated treatment.

    Parameters
    ----------
    seed : int
        Seeds the patient's seating, the plan, the sway and the movement.
    config : RoomConfig
        The room (default: the fully simulated room of ``room.toml``'s defaults).
    link : ChairLink
        The chair link (a pseudo-terminal by default).
    ct_noise_mm : float
        The plan's CT error per coordinate, mm.
    sway_mm : float
        Amplitude of the patient's breathing sway during monitoring, mm.
    movement_mm : float
        Size of the sudden movement, mm (beyond the monitoring tolerance).
    movement_after_s : (float, float)
        The movement starts at a random time in this range after monitoring started, s.
    max_frames : int
        Monitoring ends after this many frames at the latest.
    """

    seed: int = 0
    config: RoomConfig = field(default_factory=default_config)
    link: ChairLink = ChairLink.PTY
    ct_noise_mm: float = 0.1
    sway_mm: float = 0.3
    movement_mm: float = 3.0
    movement_after_s: tuple[float, float] = (1.0, 3.0)
    max_frames: int = 2000


@dataclass(frozen=True)
class DemoResult:
    """Everything the demo did, and its figures (:meth:`figures`)."""

    seed: int
    database: Path | str | None
    calibrations: tuple[CameraCalibration, ...]
    calibration_check: CalibrationCheck
    system_check: SystemCheck
    positioning: PositioningResult
    true_tumour_error_mm: float
    true_entry_axis_error_deg: float
    monitoring: MonitoringSummary | None
    audit: AuditReport
    audit_status: AuditStatus

    def shortfalls(self, *, tolerance_mm: float = 0.5, tolerance_deg: float = 0.5) -> list[str]:
        """The issue's required figures that this run missed (empty when all are met).

        Timing (processing p99 ≤ 1 ms) is not among them: it depends on the machine and is
        reported by :meth:`figures` and the monitoring benchmark.
        """
        out = []
        if not all(c.accepted for c in self.calibrations):
            out.append("a calibration was rejected")
        if not self.calibration_check.passed:
            out.append("the calibration check failed")
        if not self.system_check.passed:
            out.append(f"the system check failed: {self.system_check.reason}")
        if not self.positioning.aligned:
            out.append(f"positioning did not align the patient: {self.positioning.reason}")
        if self.true_tumour_error_mm > tolerance_mm:
            out.append(
                f"true tumour error {self.true_tumour_error_mm:.3f} mm > {tolerance_mm:g} mm"
            )
        if self.true_entry_axis_error_deg > tolerance_deg:
            out.append(
                f"true entry-axis error {self.true_entry_axis_error_deg:.3f}° > {tolerance_deg:g}°"
            )
        m = self.monitoring
        if m is None:
            out.append("monitoring did not run")
        else:
            if m.end is MonitoringEnd.FAULT and m.movement_frame is None:
                out.append(_fault_before_movement(m))
            elif m.movement_frame is None:
                out.append("the patient never moved beyond the tolerance (max_frames too small?)")
            elif m.beam_off_frame is None or m.beam_off_frame > m.movement_frame + 1:
                out.append(
                    f"beam off at frame {m.beam_off_frame}, more than one frame after the "
                    f"movement (frame {m.movement_frame})"
                )
            if m.false_holds:
                out.append(f"{m.false_holds} false hold(s)")
        if not self.audit.ok:
            out.append(f"the audit chain is broken: {self.audit.reason}")
        return out

    def figures(self) -> dict[str, Any]:
        """The ``--json`` object: the keys of issue 6 and a few more."""
        p = self.positioning
        last = p.last
        return {
            "seed": self.seed,
            "calibration": {
                c.camera: {
                    "accepted": c.accepted,
                    "sigma0": c.sigma0_mm,
                    "points": c.points,
                    "station": c.station,
                    "calibration_id": c.calibration_id,
                }
                for c in self.calibrations
            },
            "calibration_check": {
                "rmse_mm": self.calibration_check.rmse_mm,
                "max_mm": self.calibration_check.max_mm,
                "passed": self.calibration_check.passed,
                "targets": len(self.calibration_check.targets),
            },
            "system_check": {
                "passed": self.system_check.passed,
                "max_discrepancy_mm": self.system_check.max_discrepancy_mm,
                "reason": self.system_check.reason,
            },
            "positioning": {
                "iterations": len(p.iterations),
                "transform_sigma0": None if last is None else float(last.transform.sigma0),
                "tumour_error_mm": self.true_tumour_error_mm,
                "entry_axis_error_deg": self.true_entry_axis_error_deg,
                "collimator_deg": p.collimator_deg,
                "outcome": p.outcome.value,
                "reason": p.reason,
                "measured_tumour_error_mm": None if last is None else last.tumour_error_mm,
                "measured_entry_axis_error_deg": None
                if last is None
                else last.entry_axis_error_deg,
                "reference_targets": list(p.reference_ids),
            },
            "monitoring": None if self.monitoring is None else self.monitoring.figures(),
            "records": {
                "database": None if self.database is None else str(self.database),
                "audit_ok": self.audit.ok,
                "audit_entries": self.audit.entries,
                "audit_head": self.audit.head_hash,
            },
        }


def _fault_before_movement(m: MonitoringSummary) -> str:
    """The shortfall of a run that a fault (not the patient) ended before the movement: what
    held the beam, and what the operating system did not grant the loop, if anything (a loop
    at normal priority on a CPU-saturated machine can miss its heartbeat: docs/MONITORING.md).
    """
    text = f"monitoring held the beam at frame {m.beam_off_frame} before the movement: {m.reason}"
    notes = m.realtime.get("notes") or []
    if notes:
        text += f" (the loop ran without all it asked for: {'; '.join(notes)})"
    return text


def _motion(settings: DemoSettings, rng: np.random.Generator) -> PatientMotionModel:
    """Breathing sway, then one sudden movement beyond the tolerance at a random moment."""
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    lo, hi = settings.movement_after_s
    # Phase 0: the sway starts from the position the patient was aligned in.
    sway = PatientMotionModel.breathing(amplitude_mm=settings.sway_mm, period_s=4.0)
    return sway.with_sudden(
        SuddenMovement(
            at_s=float(rng.uniform(lo, hi)),
            translation_mm=settings.movement_mm * direction,
            duration_s=0.3,
        )
    )


def run_demo(
    settings: DemoSettings | None = None,
    *,
    keep: Path | None = None,
    database: Path | str | None = None,
    progress: Progress | None = None,
) -> DemoResult:
    """Run the full simulated treatment.

    Parameters
    ----------
    settings : DemoSettings, optional
    keep : Path, optional
        Directory for the records database (``spg-records.sqlite``), the stations' parameter
        files (``calibrations/``), the simulated patient's plan (``plan.txt``) and the
        thesis-style reports and plots (``reports/``); created if needed.  By default a
        temporary directory, removed at the end (and no reports are written).
    database : Path or str, optional
        The records database instead of ``spg-records.sqlite`` in that directory: a file, or a
        ``postgresql://`` URL that several rooms (demo runs) write to at once.  Kept.
    progress : callable, optional
        ``progress(stage, done, total)`` after each step.

    Returns
    -------
    DemoResult
    """
    cfg = settings if settings is not None else DemoSettings()
    report = progress or (lambda stage, done, total: None)
    directory = Path(keep) if keep is not None else Path(tempfile.mkdtemp(prefix="spg-demo-"))
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            f"cannot create the directory: {exc.strerror}", source=str(directory), field="--keep"
        ) from None
    if keep is not None:
        claim_directory(directory, cfg.seed)
    records = database if database is not None else directory / "spg-records.sqlite"
    sim = SimulatedRoom(cfg.config, seed=cfg.seed, link=cfg.link, ct_noise_mm=cfg.ct_noise_mm)
    try:
        with RecordStore.open(records) as store:
            result = _treat(cfg, sim, store, directory, report, records)
            if keep is not None:
                write_reports(store, result, directory / "reports")
    finally:
        sim.close()
        if keep is None:
            shutil.rmtree(directory, ignore_errors=True)
    return result if keep is not None or database is not None else _without_database(result)


#: The file that says which seed's simulated room a ``--keep`` directory holds.
SEED_FILE = "demo-seed.txt"


def claim_directory(directory: Path, seed: int) -> None:
    """Refuse a ``--keep`` directory that holds another seed's run; else mark it as ``seed``'s.

    Each seed is another simulated room (stations, cameras, patient): the parameter files and
    records of one are not those of the other, and continuing from them cannot work.
    """
    marker = directory / SEED_FILE
    if marker.exists():
        text = marker.read_text(encoding="utf-8").strip()
        if text != str(seed):
            raise InputError(
                f"holds the demo run of seed {text}; each seed is another simulated room, so a "
                f"run of seed {seed} needs its own directory (or the same seed again)",
                source=str(directory),
                field="--keep",
            )
        return
    write_private_text(marker, f"{seed}\n")


def write_reports(store: RecordStore, result: DemoResult, directory: Path) -> list[Path]:
    """Write the thesis-style reports and the plots of a demo run (``spg report`` does the same
    for any record); returns the files written.
    """
    directory.mkdir(parents=True, exist_ok=True)
    audit = result.audit_status  # every report of the run ends with the run's one verification
    records = {c.calibration_id: store.calibration(c.calibration_id) for c in result.calibrations}
    texts = {f"calibration-{r.camera}.txt": calibration_report(r, audit) for r in records.values()}
    texts["calibration-check.txt"] = calibration_check_report(
        store.calibration_check(result.calibration_check.check_id), records, audit
    )
    texts["system-check.txt"] = system_check_report(
        store.system_check(result.system_check.check_id), audit
    )
    texts["positioning.txt"] = positioning_run_report(store, result.positioning.run_id, audit=audit)
    written = []
    for name, text in texts.items():
        path = directory / name
        write_private_text(path, text)
        written.append(path)
    written.append(residual_plot(list(records.values()), directory / "residuals.png"))
    m = result.monitoring
    if m is not None and m.monitoring_id is not None:
        path = directory / "monitoring.txt"
        write_private_text(path, monitoring_run_report(store, m.monitoring_id, audit=audit))
        written.append(path)
        written.append(
            monitoring_plot(
                m.trace,
                store.monitoring(m.monitoring_id).tolerance_mm,  # as recorded
                directory / "monitoring.png",
                beam_off_frame=m.beam_off_frame,
                movement_frame=m.movement_frame,
            )
        )
    return written


def _without_database(result: DemoResult) -> DemoResult:
    from dataclasses import replace

    return replace(result, database=None)


def _treat(
    cfg: DemoSettings,
    sim: SimulatedRoom,
    store: RecordStore,
    directory: Path,
    report: Progress,
    database: Path | str,
) -> DemoResult:
    ctx = sim.context(store, directory / "calibrations", operator="spg demo")
    write_plan(directory / "plan.txt", sim.plan)

    calibrations = []
    n = len(ctx.cameras)
    report(DemoStage.CALIBRATION, 0, n)
    for k, slot in enumerate(ctx.cameras, start=1):
        calibrations.append(calibrate_camera(ctx, slot.channel, slot.station))
        report(DemoStage.CALIBRATION, k, n)
    report(DemoStage.CALIBRATION_CHECK, 0, 1)
    check = check_calibrations(ctx)
    report(DemoStage.CALIBRATION_CHECK, 1, 1)
    report(DemoStage.SYSTEM_CHECK, 0, 1)
    system = run_system_check(ctx)
    report(DemoStage.SYSTEM_CHECK, 1, 1)

    moves = ctx.settings.max_positioning_moves + 1
    report(DemoStage.POSITIONING, 0, moves)
    identification = identify_references(ctx, sim.plan).confirm()
    positioned = position_patient(
        ctx,
        sim.plan,
        identification,
        progress=lambda it: report(DemoStage.POSITIONING, it.number, moves),
    )
    report(DemoStage.POSITIONING, len(positioned.iterations), len(positioned.iterations))
    tumour_error, axis_error = sim.true_alignment_error(positioned.entry_id)

    summary: MonitoringSummary | None = None
    if positioned.aligned:
        summary = _monitor(cfg, sim, ctx, positioned, report)
    verified = store.verify()  # once: the result and every report of the run carry it
    return DemoResult(
        seed=cfg.seed,
        database=database,
        calibrations=tuple(calibrations),
        calibration_check=check,
        system_check=system,
        positioning=positioned,
        true_tumour_error_mm=tumour_error,
        true_entry_axis_error_deg=axis_error,
        monitoring=summary,
        audit=verified,
        audit_status=AuditStatus.from_report(verified, str(store.source)),
    )


def _monitor(
    cfg: DemoSettings,
    sim: SimulatedRoom,
    ctx: WorkflowContext,
    positioned: PositioningResult,
    report: Progress,
) -> MonitoringSummary:
    """§8.5 through the monitoring stage, with the simulator's truth for the figures.

    The loop runs as the room's ``[monitoring]`` table asks (scheduling, CPUs, BLAS threads,
    switch interval), as in ``spg monitor``: at normal priority, two CPU-bound processes on two
    cores once stretched the 25 ms of work between its first two heartbeats past the 100 ms
    limit (docs/MONITORING.md, "Real time").
    """
    ids = positioned.reference_ids
    head = sim.room.head
    truth = SimulatorTruth(
        sim.cameras,
        np.vstack(
            [head.reference.subset(ids).points, head.tumour, head.entries[positioned.entry_id]]
        ),
        sim.true_beam_from_scan(),
    )
    sim.cameras.set_motion(_motion(cfg, np.random.default_rng([cfg.seed, 11])))
    interlock = sim.interlock()
    try:
        report(DemoStage.MONITORING, 0, cfg.max_frames)
        summary = monitor_positioned(
            ctx,
            positioned,
            interlock,
            settings=MonitoringSettings(
                tolerance_mm=sim.config.tolerances.monitoring_mm,
                frame_interval_s=sim.cameras.frame_interval_s,
                max_frames=cfg.max_frames,
                realtime=RealtimeSettings.from_config(sim.config.monitoring),
            ),
            permit_reason=(
                f"spg demo: positioning run {positioned.run_id} aligned, "
                f"plan {positioned.plan_id} entry {positioned.entry_id}"
            ),
            truth=truth,
            progress=lambda done: report(DemoStage.MONITORING, done, cfg.max_frames),
            diameters_mm=head.reference.subset(ids).diameters_mm,
        )
    finally:
        interlock.close()
        sim.cameras.set_motion(None)
    report(DemoStage.MONITORING, summary.frames, summary.frames)
    return summary
