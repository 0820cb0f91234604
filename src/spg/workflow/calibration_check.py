"""The calibration check (thesis §8.1.5, §9.1): the control targets re-intersected from every
calibrated camera and compared with their survey.

"These cameras have their calibrations checked by re-intersecting the control targets using
their stored observations (image coordinates) and the calculated transformation parameters.  If
the discrepancies between the calculated and surveyed coordinates of the control targets are too
large … a re-calibration of the cameras is needed" (§8.1.5).  The discrepancies of Fig. 9.4 are
recorded as intersected minus surveyed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spg.errors import CalibrationRejected
from spg.geometry.intersection import intersect
from spg.geometry.validate import FloatArray
from spg.workflow.context import WorkflowContext
from spg.workflow.session import Stage

__all__ = ["CalibrationCheck", "check_calibrations"]

#: Fewest control targets the calibration check must re-intersect.
_MIN_COMMON_TARGETS = 6


@dataclass(frozen=True)
class CalibrationCheck:
    """The calibration check (§8.1.5, §9.1): control targets re-intersected, minus surveyed.

    Attributes
    ----------
    check_id : int
    passed : bool
    calibration_ids : tuple of int
    targets : tuple of str
        Control targets intersected (seen by at least two cameras).
    discrepancies_mm : (N, 3) ndarray
        Intersected minus surveyed, mm (the record's convention).
    rmse_mm : float
        Root mean square of the discrepancy vectors, mm.
    rmse_xyz_mm : (3,) ndarray
        RMS per coordinate (Fig. 9.4), mm.
    max_mm : float
        Largest discrepancy vector, mm.
    limit_mm : float
    """

    check_id: int
    passed: bool
    calibration_ids: tuple[int, ...]
    targets: tuple[str, ...]
    discrepancies_mm: FloatArray
    rmse_mm: float
    rmse_xyz_mm: FloatArray
    max_mm: float
    limit_mm: float

    @property
    def vectors_mm(self) -> FloatArray:
        """``(N,)`` discrepancy vector lengths, mm."""
        return np.linalg.norm(self.discrepancies_mm, axis=1)


def check_calibrations(ctx: WorkflowContext, *, limit_mm: float | None = None) -> CalibrationCheck:
    """Re-intersect the control targets from all cameras and compare with the survey (§8.1.5).

    Each camera's stored observations (the image coordinates its calibration used) and its
    calibrated parameters give the control targets seen by two or more cameras; their
    discrepancies from the surveyed coordinates decide whether the cameras must be recalibrated.

    Parameters
    ----------
    ctx : WorkflowContext
    limit_mm : float, optional
        Largest acceptable discrepancy vector (default ``ctx.settings.calibration_check_mm``).

    Raises
    ------
    StageRefused
        When a camera has no accepted calibration, or the system check demanded recalibration.
    CalibrationRejected
        When fewer than six control targets were seen by two or more cameras.
    """
    ctx.session.require(Stage.CALIBRATION_CHECK)
    limit = ctx.settings.calibration_check_mm if limit_mm is None else float(limit_mm)
    cameras = ctx.calibrated_cameras()
    records = [ctx.store.calibration(ctx.session.calibrations[n]) for n in cameras]
    control = ctx.survey.control
    index = {i: k for k, i in enumerate(control.ids)}
    obs = np.full((len(records), len(control), 2), np.nan)
    for c, record in enumerate(records):
        for pid, xy in zip(record.point_ids, record.image_mm, strict=True):
            if pid in index:
                obs[c, index[pid]] = xy
    result = intersect(list(cameras.values()), obs)
    ok = result.intersected
    targets = tuple(i for i, good in zip(control.ids, ok, strict=True) if good)
    d = result.points[ok] - control.points[ok]
    vectors = np.linalg.norm(d, axis=1)
    if len(targets) < _MIN_COMMON_TARGETS:
        raise CalibrationRejected(
            f"the calibration check needs at least {_MIN_COMMON_TARGETS} control targets seen "
            f"by two or more cameras, found {len(targets)}: recalibrate the cameras (§8.1.5)"
        )
    rmse = float(np.sqrt(np.mean(vectors**2)))
    rmse_xyz = np.sqrt(np.mean(d**2, axis=0))
    largest = float(vectors.max())
    passed = largest <= limit
    ids = tuple(r.id for r in records)
    check_id = ctx.store.record_calibration_check(
        calibration_ids=ids,
        targets=targets,
        discrepancies_mm=d,
        rmse_mm=rmse,
        max_mm=largest,
        limit_mm=limit,
        passed=passed,
    )
    ctx.session = ctx.session.calibration_checked(ids, passed)
    return CalibrationCheck(
        check_id=check_id,
        passed=passed,
        calibration_ids=ids,
        targets=targets,
        discrepancies_mm=d,
        rmse_mm=rmse,
        rmse_xyz_mm=rmse_xyz,
        max_mm=largest,
        limit_mm=limit,
    )
