"""Writing the records of calibration, calibration check and system check (thesis §8.1, §8.3)."""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping, Sequence
from typing import Any

from numpy.typing import ArrayLike

from spg.errors import InputError
from spg.store import db
from spg.store.audit import RowRange
from spg.store.convert import (
    finite,
    json_object,
    matrix,
    names,
    nonnegative,
    optional_int,
    text,
    whole,
)
from spg.store.core import StoreCore
from spg.store.mapping import to_row
from spg.store.records import CalibrationCheckRecord, CalibrationRecord, SystemCheckRecord

__all__ = ["CalibrationWrites"]


class CalibrationWrites(StoreCore):
    """Record methods for camera calibration (§8.1.5), its check and the system check (§8.3)."""

    def record_calibration(
        self,
        *,
        camera: str,
        station: str,
        point_ids: Sequence[str],
        image_mm: ArrayLike,
        residuals_mm: ArrayLike | None,
        parameters: Mapping[str, float],
        std_devs: Mapping[str, float],
        sigma0_mm: float | None,
        dof: int,
        iterations: int,
        accepted: bool,
        reason: str | None = None,
        channel: int | None = None,
        threshold: int | None = None,
        details: Mapping[str, Any] | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record one DLT calibration of ``camera`` at ``station``, accepted or rejected (§8.1.5).

        Parameters
        ----------
        camera, station : str
            Names; a camera or station is created on first use.
        point_ids : sequence of str
            The control targets observed (N distinct ids).
        image_mm : (N, 2) array_like
            Their image coordinates, mm.
        residuals_mm : (N, 2) array_like or None
            Image residuals, mm; ``None`` if the adjustment did not get that far.
        parameters, std_devs : mapping of str to float
            Parameters (``b11`` … ``b33``, ``k1`` … ``p2``) and standard deviations of those
            estimated; ``std_devs`` keys must be parameter keys.
        sigma0_mm : float or None
            A-posteriori σ̂0, mm (required when accepted).
        dof, iterations : int
            Degrees of freedom and iterations of the adjustment.
        accepted : bool
            Whether the calibration passed the rejection rules; a rejected one needs a ``reason``.
        reason : str, optional
            Why it was rejected (or a remark).
        channel, threshold : int, optional
            Camera channel and image threshold used (§8.1.2-8.1.3).
        details : mapping, optional
            Other values (aspect ratio, …), JSON-ready.
        at : datetime, optional
            When it was computed.

        Returns
        -------
        int
            The calibration id.
        """
        camera = text(camera, "camera", max_length=64)
        station = text(station, "station", max_length=64)
        ids = names(point_ids, "point_ids")
        image = matrix(image_mm, 2, "image_mm", rows=len(ids))
        residuals = (
            None if residuals_mm is None else matrix(residuals_mm, 2, "residuals_mm", rows=len(ids))
        )
        params = {
            text(k, "parameters"): finite(v, f"parameters.{k}") for k, v in parameters.items()
        }
        sigmas = {text(k, "std_devs"): nonnegative(v, f"std_devs.{k}") for k, v in std_devs.items()}
        if not set(sigmas) <= set(params):
            extra = ", ".join(sorted(set(sigmas) - set(params)))
            raise InputError(
                f"standard deviations of unknown parameters: {extra}", field="std_devs"
            )
        accepted = bool(accepted)
        sigma0 = None if sigma0_mm is None else nonnegative(sigma0_mm, "sigma0_mm")
        if accepted and (sigma0 is None or not params or residuals is None):
            raise InputError(
                "an accepted calibration needs parameters, residuals_mm and sigma0_mm",
                field="accepted",
            )
        if not accepted and reason is None:
            raise InputError("a rejected calibration needs a reason", field="reason")
        points = [
            {
                "id": pid,
                "x_mm": float(image[i, 0]),
                "y_mm": float(image[i, 1]),
                "vx_mm": None if residuals is None else float(residuals[i, 0]),
                "vy_mm": None if residuals is None else float(residuals[i, 1]),
            }
            for i, pid in enumerate(ids)
        ]
        now = self._now(at)
        with self._write("calibration") as session:
            rows: list[RowRange] = []
            named = {
                "camera_id": self._named(session, db.CameraRow, camera, now, rows),
                "station_id": self._named(session, db.StationRow, station, now, rows),
                "points": points,
            }
            row = to_row(
                db.Calibration,
                CalibrationRecord,
                named,
                created_at=now,
                channel=optional_int(channel, "channel", minimum=0),
                threshold=optional_int(threshold, "threshold", minimum=0),
                parameters=params,
                std_devs=sigmas,
                sigma0_mm=sigma0,
                dof=whole(dof, "dof", minimum=0),
                iterations=whole(iterations, "iterations", minimum=0),
                accepted=accepted,
                reason=None if reason is None else text(reason, "reason"),
                details=json_object(details, "details"),
            )
            summary = {"camera": camera, "station": station, "accepted": accepted}
            return self._insert(session, row, "calibration", summary | {"sigma0_mm": sigma0}, rows)

    def record_calibration_check(
        self,
        *,
        calibration_ids: Sequence[int],
        targets: Sequence[str],
        discrepancies_mm: ArrayLike,
        rmse_mm: float,
        max_mm: float,
        limit_mm: float,
        passed: bool,
        at: dt.datetime | None = None,
    ) -> int:
        """Record a calibration check: control targets re-intersected from all cameras (§8.1.5).

        Parameters
        ----------
        calibration_ids : sequence of int
            The calibrations checked (must exist).
        targets : sequence of str
            Control target ids (N).
        discrepancies_mm : (N, 3) array_like
            Intersected minus surveyed coordinates, mm.
        rmse_mm, max_mm, limit_mm : float
            RMS and largest discrepancy, and the limit applied, mm.
        passed : bool
            Must agree with ``max_mm <= limit_mm``.

        Returns
        -------
        int
            The check id.
        """
        d, rmse, largest, limit = _check_values(
            targets, discrepancies_mm, rmse_mm, max_mm, limit_mm, with_rmse=True
        )
        _agree(bool(passed), largest, limit)
        now = self._now(at)
        with self._write("calibration check") as session:
            row = to_row(
                db.CalibrationCheck,
                CalibrationCheckRecord,
                {"discrepancies_mm": d},
                created_at=now,
                calibration_ids=self._calibration_ids(session, calibration_ids),
                rmse_mm=rmse,
                max_mm=largest,
                limit_mm=limit,
                passed=bool(passed),
            )
            return self._insert(session, row, "calibration_check", _check_payload(row, largest))

    def record_system_check(
        self,
        *,
        calibration_ids: Sequence[int],
        targets: Sequence[str],
        discrepancies_mm: ArrayLike,
        max_mm: float,
        limit_mm: float,
        passed: bool,
        reason: str | None = None,
        at: dt.datetime | None = None,
    ) -> int:
        """Record a system check: chair targets at chair zero against their survey (§8.3).

        Parameters are as for :meth:`record_calibration_check`; ``reason`` says why it failed.

        Returns
        -------
        int
            The check id.
        """
        d, _, largest, limit = _check_values(
            targets, discrepancies_mm, None, max_mm, limit_mm, with_rmse=False
        )
        # §8.3: a chair target that cannot be found fails the check whatever the discrepancies
        # of the others; such a failure must say why.
        _agree(bool(passed), largest, limit, failed_for=reason)
        now = self._now(at)
        with self._write("system check") as session:
            row = to_row(
                db.SystemCheck,
                SystemCheckRecord,
                {"discrepancies_mm": d},
                created_at=now,
                calibration_ids=self._calibration_ids(session, calibration_ids),
                max_mm=largest,
                limit_mm=limit,
                passed=bool(passed),
                reason=None if reason is None else text(reason, "reason"),
            )
            return self._insert(session, row, "system_check", _check_payload(row, largest))


def _check_values(
    targets: Sequence[str],
    discrepancies_mm: ArrayLike,
    rmse_mm: Any,
    max_mm: float,
    limit_mm: float,
    *,
    with_rmse: bool,
) -> tuple[list[dict[str, Any]], float, float, float]:
    """The validated figures of a check: ``{"id", "d_mm"}`` per target, RMSE (NaN for a check
    that has none), max and limit, in this order (the first bad one is reported).
    """
    ids = names(targets, "targets")
    d = matrix(discrepancies_mm, 3, "discrepancies_mm", rows=len(ids))
    rmse = nonnegative(rmse_mm, "rmse_mm") if with_rmse else float("nan")
    largest, limit = nonnegative(max_mm, "max_mm"), nonnegative(limit_mm, "limit_mm")
    return [{"id": t, "d_mm": d[i].tolist()} for i, t in enumerate(ids)], rmse, largest, limit


def _check_payload(row: db.CalibrationCheck | db.SystemCheck, largest: float) -> dict[str, Any]:
    """What the audit entry of a check says about it."""
    return {"calibration_ids": row.calibration_ids, "passed": row.passed, "max_mm": largest}


def _agree(passed: bool, largest: float, limit: float, failed_for: str | None = None) -> None:
    """A check that passed must have its largest discrepancy within the limit, and vice versa.

    A check may also fail within the limit when ``failed_for`` gives another reason.
    """
    if not passed and largest <= limit and failed_for:
        return
    if passed != (largest <= limit):
        state = "passed" if passed else "failed"
        raise InputError(
            f"check {state} but max_mm {largest:g} vs limit_mm {limit:g} says otherwise",
            field="passed",
        )
