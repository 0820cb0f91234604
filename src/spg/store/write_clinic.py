"""Writing the clinic's records: fractions, and which field of which fraction a run positions."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import select
from sqlalchemy.orm import Session

from spg.errors import InputError
from spg.store import db, queries
from spg.store.audit import RowRange
from spg.store.convert import text
from spg.store.core import StoreCore

__all__ = ["ClinicWrites"]


class ClinicWrites(StoreCore):
    """Record methods for fractions (treatment sessions) and their fields (see spg.store.clinic)."""

    def open_fraction(
        self,
        *,
        plan_id: int,
        room: str,
        operator: str,
        new: bool = False,
        at: dt.datetime | None = None,
    ) -> int:
        """The fraction of ``plan_id`` being treated in ``room`` today, started if need be.

        The plan's latest fraction is continued when it was started in the same room on the
        same (UTC) day, so every stage command of one session and every field of the day land
        in one fraction; otherwise, or with ``new``, the next fraction is started (numbered 1,
        2, … per plan).

        Parameters
        ----------
        plan_id : int
        room : str
            The room's name (``room.toml`` ``name``).
        operator : str
            Who starts the fraction.
        new : bool
            Start a new fraction even if one was started today (a second session that day).

        Returns
        -------
        int
            The fraction id.
        """
        where = text(room, "room", max_length=128)
        who = text(operator, "operator", max_length=128)
        now = self._now(at)
        with self._write("fraction") as session:
            plan = queries.require(session, db.PlanRow, plan_id, "plan_id")
            latest = session.scalars(
                select(db.Fraction)
                .where(db.Fraction.plan_id == plan.id)
                .order_by(db.Fraction.number.desc())
                .limit(1)
            ).first()
            if (
                not new
                and latest is not None
                and latest.room == where
                and latest.created_at.astimezone(dt.UTC).date() == now.astimezone(dt.UTC).date()
            ):
                return latest.id
            number = 1 if latest is None else latest.number + 1
            row = db.Fraction(
                created_at=now, plan_id=plan.id, number=number, room=where, operator=who
            )
            rows = [self._add(session, row)]
            payload = {"id": row.id, "plan_id": plan.id, "number": number, "room": where}
            self._audit(session, "fraction", payload | {"operator": who}, rows)
            return row.id

    def _link_field(
        self,
        session: Session,
        run: db.PositioningRun,
        fraction_id: int,
        operator: str | None,
        now: dt.datetime,
    ) -> RowRange:
        """Record ``run`` as the positioning of its entry point's field in ``fraction_id``."""
        fraction = queries.require(session, db.Fraction, fraction_id, "fraction_id")
        if fraction.plan_id != run.plan_id:
            raise InputError(
                f"fraction {fraction.id} belongs to plan {fraction.plan_id}, not {run.plan_id}",
                field="fraction_id",
            )
        field = session.scalars(
            select(db.TreatmentField).where(
                db.TreatmentField.plan_id == run.plan_id,
                db.TreatmentField.entry_point == run.entry_point,
            )
        ).first()
        if field is None:  # a plan recorded before revision 0006_clinic has no fields
            raise InputError(
                f"plan {run.plan_id} has no field {run.entry_point!r} (recorded before fields "
                "were); record the plan again",
                field="fraction_id",
            )
        who = fraction.operator if operator is None else text(operator, "operator", max_length=128)
        link = db.FieldPositioning(
            created_at=now,
            fraction_id=fraction.id,
            field_id=field.id,
            positioning_run_id=run.id,
            operator=who,
        )
        return self._add(session, link)
