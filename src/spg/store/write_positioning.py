"""Writing the records of patient positioning: plan, runs, iterations, chair (thesis §8.4)."""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping, Sequence

from numpy.typing import ArrayLike
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from spg.errors import InputError
from spg.store import db, queries
from spg.store.audit import RowRange
from spg.store.clinic import fingerprint
from spg.store.convert import (
    aware,
    enum_member,
    finite,
    names,
    nonnegative,
    text,
    vector,
    whole,
)
from spg.store.db import PlanItemKind, PositioningOutcome
from spg.store.mapping import to_row
from spg.store.records import (
    ChairExchangeRecord,
    PlanPoint,
    PlanRecord,
    PositioningIterationRecord,
    PositioningRecord,
    PositioningResultRecord,
)
from spg.store.write_clinic import ClinicWrites

__all__ = ["PositioningWrites"]


class PositioningWrites(ClinicWrites):
    """Record methods for plans, positioning runs and iterations, and chair exchanges (§8.4)."""

    def record_plan(
        self,
        *,
        patient_id: str,
        points: Sequence[PlanPoint],
        source: str | None = None,
        dicom: Mapping[str, str] | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record a patient plan: named points with their scan coordinates (§8.2.2).

        The patient is recorded with their first plan, and each entry point becomes a field of
        the plan.  The same plan again (same patient and points, same fingerprint, from
        whichever file) is not recorded twice: its id is returned.

        Parameters
        ----------
        patient_id : str
        points : sequence of PlanPoint
            Distinct names; ``scan_mm`` finite, mm.
        source : str, optional
            The plan file it was read from.
        dicom : mapping of str to str, optional
            DICOM provenance of an imported plan (UIDs, beam number), kept in ``plan_dicom``.

        Returns
        -------
        int
            The plan id (an existing one for a plan already recorded).
        """
        patient = text(patient_id, "patient_id", max_length=128)
        if isinstance(points, str | bytes) or len(points) == 0:
            raise InputError("a plan needs at least one point", field="points")
        for i, p in enumerate(points):
            if not isinstance(p, PlanPoint):
                raise InputError(
                    f"expected PlanPoint, got {type(p).__name__}", field=f"points[{i}]"
                )
        point_names = names([p.name for p in points], "points")
        kinds = [
            enum_member(PlanItemKind, p.kind, f"points[{i}].kind") for i, p in enumerate(points)
        ]
        coords = [vector(p.scan_mm, 3, f"points[{i}].scan_mm") for i, p in enumerate(points)]
        now = self._now(at)
        key = fingerprint(
            [(n, k.value, c) for n, k, c in zip(point_names, kinds, coords, strict=True)]
        )
        with self._write("plan") as session:
            rows: list[RowRange] = []
            patient_row = session.scalars(
                select(db.Patient).where(db.Patient.identifier == patient)
            ).first()
            if patient_row is None:
                patient_row = db.Patient(created_at=now, identifier=patient)
                rows.append(self._add(session, patient_row))
            else:
                known = session.scalar(
                    select(db.PatientPlan.plan_id)
                    .where(
                        db.PatientPlan.patient_id == patient_row.id,
                        db.PatientPlan.fingerprint == key,
                    )
                    .order_by(db.PatientPlan.id.desc())
                    .limit(1)
                )
                if known is not None:
                    return int(known)  # the same plan again: nothing new to record
            plan = to_row(db.PlanRow, PlanRecord, created_at=now, patient_id=patient, source=source)
            rows.append(self._add(session, plan))
            items = [
                db.PlanItem(plan_id=plan.id, name=n, kind=k, x_mm=c[0], y_mm=c[1], z_mm=c[2])
                for n, k, c in zip(point_names, kinds, coords, strict=True)
            ]
            rows.append(self._add(session, *items))
            provenance = [
                db.PlanDicom(
                    plan_id=plan.id,
                    key=text(k, "dicom", max_length=64),
                    value=text(v, f"dicom.{k}"),
                )
                for k, v in (dicom or {}).items()
            ]
            if provenance:
                rows.append(self._add(session, *provenance))
            link = db.PatientPlan(
                created_at=now, patient_id=patient_row.id, plan_id=plan.id, fingerprint=key
            )
            rows.append(self._add(session, link))
            fields = [
                db.TreatmentField(created_at=now, plan_id=plan.id, entry_point=n)
                for n, k in zip(point_names, kinds, strict=True)
                if k is PlanItemKind.ENTRY
            ]
            if fields:
                rows.append(self._add(session, *fields))
            payload = {
                "id": plan.id,
                "patient_id": patient,
                "points": len(items),
                "fields": [f.entry_point for f in fields],
            }
            self._audit(session, "plan", payload, rows)
            return plan.id

    def start_positioning(
        self,
        *,
        plan_id: int,
        system_check_id: int,
        entry_point: str,
        tolerance_mm: float,
        tolerance_deg: float,
        max_iterations: int,
        fraction_id: int | None = None,
        operator: str | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record the start of positioning for ``plan_id`` after a passed system check (§8.4).

        With ``fraction_id`` (see :meth:`open_fraction`) the run is recorded as the positioning
        of the field ``entry_point`` in that fraction, by ``operator`` (default: the fraction's).

        Raises
        ------
        InputError
            Unknown plan or check, a check that did not pass, an entry point not in the plan, a
            fraction of another plan.

        Returns
        -------
        int
            The positioning run id.
        """
        entry = text(entry_point, "entry_point", max_length=64)
        tol_mm, tol_deg = (
            nonnegative(tolerance_mm, "tolerance_mm"),
            nonnegative(tolerance_deg, "tolerance_deg"),
        )
        most = whole(max_iterations, "max_iterations", minimum=1)
        now = self._now(at)
        with self._write("positioning start") as session:
            plan = queries.require(session, db.PlanRow, plan_id, "plan_id")
            check = queries.require(session, db.SystemCheck, system_check_id, "system_check_id")
            if not check.passed:
                raise InputError(f"system check {check.id} did not pass", field="system_check_id")
            kind = session.scalars(
                select(db.PlanItem.kind).where(
                    db.PlanItem.plan_id == plan.id, db.PlanItem.name == entry
                )
            ).first()
            if kind is not PlanItemKind.ENTRY:
                raise InputError(
                    f"plan {plan.id} has no entry point {entry!r}", field="entry_point"
                )
            row = to_row(
                db.PositioningRun,
                PositioningRecord,
                created_at=now,
                plan_id=plan.id,
                system_check_id=check.id,
                entry_point=entry,
                tolerance_mm=tol_mm,
                tolerance_deg=tol_deg,
                max_iterations=most,
            )
            rows = [self._add(session, row)]
            payload: dict[str, object] = {
                "id": row.id,
                "plan_id": plan.id,
                "system_check_id": check.id,
            }
            if fraction_id is not None:
                rows.append(self._link_field(session, row, fraction_id, operator, now))
                payload["fraction_id"] = fraction_id
            self._audit(session, "positioning.start", payload, rows)
            return row.id

    def record_iteration(
        self,
        *,
        run_id: int,
        number: int,
        transform_sigma0_mm: float,
        scale: float,
        tumour_beam_mm: ArrayLike,
        entry_beam_mm: ArrayLike,
        tumour_error_mm: float,
        entry_axis_error_deg: float,
        within_tolerance: bool,
        reference_residuals_mm: Mapping[str, ArrayLike] | None = None,
        move_translation_mm: ArrayLike | None = None,
        move_alpha_deg: float | None = None,
        move_beta_deg: float | None = None,
        move_iec61217: Mapping[str, float] | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record one positioning iteration and the move commanded, if any (§8.4.2-8.4.5).

        Parameters
        ----------
        run_id : int
            An unfinished positioning run.
        number : int
            1, 2, … in order.
        transform_sigma0_mm, scale : float
            σ̂0 and scale of the scan → beam similarity transform (Eq. 8.1).
        tumour_beam_mm, entry_beam_mm : (3,) array_like
            Tumour and entry point in the beam frame, mm.
        tumour_error_mm, entry_axis_error_deg : float
            Their misalignment, mm and degrees.
        within_tolerance : bool
        reference_residuals_mm : mapping of str to (3,) array_like, optional
            Transform residuals per reference target, mm.
        move_translation_mm : (3,) array_like, optional
            Translation sent to the chair (Eq. 8.3-8.5), mm; with ``move_alpha_deg`` and
            ``move_beta_deg`` (Eq. 8.6-8.7), all three or none.
        move_iec61217 : mapping, optional
            The same move in IEC 61217 table-top terms (``lateral_mm``, ``longitudinal_mm``,
            ``vertical_mm``, ``pitch_deg``, ``roll_deg``, ``rotation_deg``,
            ``beam_line_gantry_deg``); only with a move.

        Returns
        -------
        int
            The iteration id.
        """
        residuals = [
            {
                "id": text(k, "reference_residuals_mm"),
                "v_mm": vector(v, 3, f"reference_residuals_mm.{k}"),
            }
            for k, v in (reference_residuals_mm or {}).items()
        ]
        given = [
            move_translation_mm is not None,
            move_alpha_deg is not None,
            move_beta_deg is not None,
        ]
        if any(given) and not all(given):
            raise InputError("give the translation and both rotations, or none", field="move")
        iec: dict[str, float] | None = None
        if move_iec61217 is not None:
            if not all(given):
                raise InputError("IEC 61217 terms need the move they describe", field="move")
            keys = (
                "lateral_mm",
                "longitudinal_mm",
                "vertical_mm",
                "pitch_deg",
                "roll_deg",
                "rotation_deg",
                "beam_line_gantry_deg",
            )
            if set(move_iec61217) != set(keys):
                raise InputError(f"expected the keys {', '.join(keys)}", field="move_iec61217")
            iec = {k: finite(move_iec61217[k], f"move_iec61217.{k}") for k in keys}
        now = self._now(at)
        with self._write("positioning iteration") as session:
            run = self._open_run(session, run_id)
            done = session.scalar(
                select(func.count()).where(db.PositioningIteration.run_id == run.id)
            )
            n = whole(number, "number", minimum=1)
            if n != (done or 0) + 1:
                raise InputError(
                    f"run {run.id} expects iteration {(done or 0) + 1}, got {n}", field="number"
                )
            row = to_row(
                db.PositioningIteration,
                PositioningIterationRecord,
                {"run_id": run.id, "reference_residuals_mm": residuals},
                number=n,
                created_at=now,
                transform_sigma0_mm=nonnegative(transform_sigma0_mm, "transform_sigma0_mm"),
                scale=finite(scale, "scale"),
                tumour_beam_mm=vector(tumour_beam_mm, 3, "tumour_beam_mm"),
                entry_beam_mm=vector(entry_beam_mm, 3, "entry_beam_mm"),
                tumour_error_mm=nonnegative(tumour_error_mm, "tumour_error_mm"),
                entry_axis_error_deg=nonnegative(entry_axis_error_deg, "entry_axis_error_deg"),
                within_tolerance=bool(within_tolerance),
                move_translation_mm=None
                if move_translation_mm is None
                else vector(move_translation_mm, 3, "move_translation_mm"),
                move_alpha_deg=None
                if move_alpha_deg is None
                else finite(move_alpha_deg, "move_alpha_deg"),
                move_beta_deg=None
                if move_beta_deg is None
                else finite(move_beta_deg, "move_beta_deg"),
            )
            rows = [self._add(session, row)]
            if iec is not None:
                rows.append(self._add(session, db.TableTopCorrection(iteration_id=row.id, **iec)))
            payload = {
                "id": row.id,
                "run_id": run.id,
                "number": n,
                "tumour_error_mm": row.tumour_error_mm,
            }
            self._audit(session, "positioning.iteration", payload, rows)
            return row.id

    def _open_run(self, session: Session, run_id: int) -> db.PositioningRun:
        return self._unfinished(
            session, db.PositioningRun, run_id, "run_id", db.PositioningResult.run_id
        )

    def finish_positioning(
        self,
        *,
        run_id: int,
        outcome: PositioningOutcome,
        collimator_deg: float | None = None,
        reason: str | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record how positioning run ``run_id`` ended, with the collimator angle λ (§8.4.5).

        The iteration count and final errors are taken from the stored iterations; ``ALIGNED``
        needs a last iteration within tolerance.

        Returns
        -------
        int
            The result id.
        """
        result = enum_member(PositioningOutcome, outcome, "outcome")
        lam = None if collimator_deg is None else finite(collimator_deg, "collimator_deg")
        now = self._now(at)
        with self._write("positioning result") as session:
            run = self._open_run(session, run_id)
            last = session.scalars(
                select(db.PositioningIteration)
                .where(db.PositioningIteration.run_id == run.id)
                .order_by(db.PositioningIteration.number.desc())
                .limit(1)
            ).first()
            if result is PositioningOutcome.ALIGNED and (last is None or not last.within_tolerance):
                raise InputError(
                    f"run {run.id} cannot be aligned: its last iteration is not within tolerance",
                    field="outcome",
                )
            row = to_row(
                db.PositioningResult,
                PositioningResultRecord,
                {"run_id": run.id},
                created_at=now,
                outcome=result,
                iterations=0 if last is None else last.number,
                tumour_error_mm=None if last is None else last.tumour_error_mm,
                entry_axis_error_deg=None if last is None else last.entry_axis_error_deg,
                collimator_deg=lam,
                reason=None if reason is None else text(reason, "reason"),
            )
            payload = {"run_id": run.id, "outcome": result, "collimator_deg": lam}
            return self._insert(session, row, "positioning.finish", payload)

    def record_chair_exchange(
        self,
        *,
        sequence: int,
        sent: str,
        received: str | None,
        status: str,
        sent_at: dt.datetime | None = None,
        received_at: dt.datetime | None = None,
        positioning_run_id: int | None = None,
    ) -> int:
        """Record one command line sent to the chair and its reply, verbatim (§8.4.4).

        Parameters
        ----------
        sequence : int
            The protocol's sequence number.
        sent, received : str
            The raw lines (``received`` ``None``: no reply, e.g. a timeout).
        status : str
            The outcome in the protocol's words (``"ok"``, ``"timeout"``, ``"refused"`` …).
        positioning_run_id : int, optional
            The positioning run the move belongs to.

        Returns
        -------
        int
            The exchange id.
        """
        seq = whole(sequence, "sequence", minimum=0)
        line = text(sent, "sent")
        reply = None if received is None else text(received, "received", empty=True)
        state = text(status, "status", max_length=64)
        t_sent = self._now(sent_at, "sent_at")
        t_received = None if received_at is None else aware(received_at, "received_at")
        with self._write("chair exchange") as session:
            run = None
            if positioning_run_id is not None:
                run = queries.require(
                    session, db.PositioningRun, positioning_run_id, "positioning_run_id"
                ).id
            row = to_row(
                db.ChairExchange,
                ChairExchangeRecord,
                positioning_run_id=run,
                sequence=seq,
                sent_at=t_sent,
                sent=line,
                received_at=t_received,
                received=reply,
                status=state,
            )
            payload = {"sequence": seq, "status": state}
            return self._insert(session, row, "chair_exchange", payload)
