"""The photogrammetric core on files: what ``spg intersect``, ``spg transform``, ``spg bundle``
and ``spg survey`` do between parsing their arguments and printing the result.

Each function reads its files through :mod:`spg.formats`, calls the geometry and returns the
geometry's result (with the ids it needs to be reported); :mod:`spg.report.core`,
:mod:`spg.report.bundle` and :mod:`spg.report.survey` render it.  Bad input raises
:class:`~spg.errors.InputError` naming the file, line or option.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from spg.errors import InputError
from spg.formats.points import PointTable, match_ids, read_points
from spg.geometry.choices import DistortionModel, VerticalAngle

if TYPE_CHECKING:
    from spg.geometry.bundle.bal_adjust import BALResult
    from spg.geometry.bundle.result import BundleResult
    from spg.geometry.camera import ProjectiveCamera
    from spg.geometry.control_check import ControlCheck
    from spg.geometry.dlt_calibration import DLTCalibration
    from spg.geometry.intersection import Intersections
    from spg.geometry.pixel import PixelGeometry
    from spg.geometry.similarity_fit import SimilarityFit, TransformedPoints
    from spg.geometry.survey import SurveyResult

# Each task imports the geometry and formats it needs inside its function, so that a command
# starts by loading only its own task (issue 15's start-up goal).

__all__ = [
    "CalibrateRun",
    "IntersectRun",
    "TransformRun",
    "adjust_project",
    "calibrate_files",
    "check_against_survey",
    "intersect_files",
    "read_cameras",
    "survey_files",
    "transform_files",
]


@dataclass(frozen=True, eq=False)
class CalibrateRun:
    """A camera calibrated from files (§8.1.5).

    Attributes
    ----------
    calibration : DLTCalibration
        Accepted or rejected, with its reason.
    image_mm : dict of str to (2,) ndarray
        The observed image coordinates per target, mm (Eq. 2.52-2.53).
    """

    calibration: DLTCalibration
    image_mm: dict[str, np.ndarray]


@dataclass(frozen=True, eq=False)
class IntersectRun:
    """Targets intersected from files (§8.1.5, §8.3), and their check against control (§9.1).

    Attributes
    ----------
    ids : tuple of str
        Every observed target, in the order first observed.
    result : Intersections
        The intersection of each target (beam or control frame, mm).
    checked : list of str or None
        The targets compared with the control (``None`` without a control file).
    check : ControlCheck or None
        The comparison (``None`` when no target could be compared).
    """

    ids: tuple[str, ...]
    result: Intersections
    checked: list[str] | None = None
    check: ControlCheck | None = None


@dataclass(frozen=True, eq=False)
class TransformRun:
    """A similarity fitted between two point files (Eq. 8.1-8.2) and further points carried over.

    Attributes
    ----------
    fit : SimilarityFit
    moved : TransformedPoints or None
        The further points in the new frame with their standard deviations (mm).
    moved_ids : tuple of str
        Their ids.
    """

    fit: SimilarityFit
    moved: TransformedPoints | None = None
    moved_ids: tuple[str, ...] = ()


def read_cameras(
    calibrations: list[Path], observations: list[Path]
) -> tuple[list[ProjectiveCamera], list[PointTable], tuple[str, ...], np.ndarray]:
    """Cameras, observation tables, all target ids and the ``(C, N, 2)`` image-mm array."""
    from spg.formats.calibration import load_calibration

    if len(observations) != len(calibrations):
        raise InputError(
            f"{len(calibrations)} --camera option(s) but {len(observations)} observation "
            "file(s): give --camera CAL.json OBS for every camera",
            field="--camera",
        )
    cameras: list[ProjectiveCamera] = []
    tables: list[PointTable] = []
    image_mm: list[np.ndarray] = []
    for cal, obs in zip(calibrations, observations, strict=True):
        camera = load_calibration(cal)
        if camera.pixel is None:
            raise InputError(
                "the calibration has no pixel geometry, so pixel observations cannot be "
                "converted to image mm",
                source=str(cal),
                field="pixel",
            )
        table = read_points(obs, 2)
        cameras.append(camera)
        tables.append(table)
        image_mm.append(camera.pixel.to_image_mm(table.values))  # Eq. 2.52-2.53
    ids = tuple(dict.fromkeys(i for t in tables for i in t.ids))
    column = {i: k for k, i in enumerate(ids)}
    obs_mm = np.full((len(cameras), len(ids), 2), np.nan)
    for c, (table, xy) in enumerate(zip(tables, image_mm, strict=True)):
        obs_mm[c, [column[i] for i in table.ids]] = xy
    return cameras, tables, ids, obs_mm


def check_against_survey(
    control: Path, ids: tuple[str, ...], result: Intersections, tables: list[PointTable]
) -> tuple[list[str], ControlCheck | None]:
    """Compare the intersected targets with the surveyed control (intersected − surveyed)."""
    from spg.geometry.control_check import check_against_control

    surveyed = read_points(control, 3)
    known = set(surveyed.ids)
    for table in tables:  # every observed target must be a control target (§9.1)
        for point_id, line in zip(table.ids, table.lines, strict=True):
            if point_id not in known:
                raise InputError(
                    f"id {point_id!r} has no partner in {surveyed.source}",
                    source=table.source,
                    line=line,
                )
    done = [k for k, ok in enumerate(result.intersected) if ok]
    if not done:
        return [], None
    checked = [ids[k] for k in done]
    return checked, check_against_control(result.points[done], surveyed.subset(checked).values)


def calibrate_files(
    control: Path,
    observations: Path,
    pixel: PixelGeometry,
    *,
    distortion: DistortionModel = DistortionModel.NONE,
    initial: Path | None = None,
    sigma0_limit: float = 0.010,
    remove_gross_errors: bool = False,
    out: Path | None = None,
) -> CalibrateRun:
    """Calibrate one camera by the DLT (Eq. 2.50-2.51) from a control and an observation file.

    Parameters
    ----------
    control : Path
        Control points, ``id X Y Z`` (mm).
    observations : Path
        Observed targets, ``id column row`` (pixels); every id must be a control point.
    pixel : PixelGeometry
        The raster that turns pixels into image mm (Eq. 2.52-2.53).
    distortion : DistortionModel
        Additional parameters to estimate (Eq. 2.45).
    initial : Path, optional
        A previous calibration file: provisional values (§8.1.5).
    sigma0_limit : float
        Largest acceptable σ̂0, mm.
    remove_gross_errors : bool
        Remove the worst suspect and re-adjust until none.
    out : Path, optional
        Where to write the calibration file — only when it is accepted.
    """
    from spg.formats.calibration import load_calibration, save_calibration
    from spg.geometry.dlt_calibration import calibrate_dlt

    control_table, obs_table = match_ids(read_points(control, 3), read_points(observations, 2))
    image_mm = pixel.to_image_mm(obs_table.values)
    previous = load_calibration(initial) if initial is not None else None
    cal = calibrate_dlt(
        control_table.values,
        image_mm,
        obs_table.ids,
        distortion=distortion,
        initial=previous,
        pixel=pixel,
        sigma0_limit=sigma0_limit,
        remove_gross_errors=remove_gross_errors,
    )
    if out is not None and cal.accepted:
        save_calibration(out, cal)
    return CalibrateRun(cal, dict(zip(obs_table.ids, image_mm, strict=True)))


def intersect_files(
    calibrations: list[Path], observations: list[Path], control: Path | None = None
) -> IntersectRun:
    """Intersect the targets of one observation file (pixels) per calibration file.

    Parameters
    ----------
    calibrations, observations : list of Path
        A calibration file and its observation file (``id column row``) per camera.
    control : Path, optional
        Surveyed control (``id X Y Z``, mm) to compare the intersected targets with.
    """
    from spg.geometry.intersection import intersect

    cameras, tables, ids, obs_mm = read_cameras(calibrations, observations)
    result = intersect(cameras, obs_mm)
    if control is None:
        return IntersectRun(ids, result)
    checked, check = check_against_survey(control, ids, result, tables)
    return IntersectRun(ids, result, checked, check)


def transform_files(
    old: Path,
    new: Path,
    *,
    fixed_scale: bool = False,
    apply: Path | None = None,
    sigma: float | None = None,
) -> TransformRun:
    """Fit new = t + s·R·old to the common points of two files (Eq. 8.1-8.2).

    Parameters
    ----------
    old, new : Path
        Point files (``id X Y Z``, mm); every id of ``new`` must be in ``old``.
    fixed_scale : bool
        Hold the scale at 1 (6 parameters).
    apply : Path, optional
        Further old-frame points to carry into the new frame with their standard deviations.
    sigma : float, optional
        A-priori standard deviation of the new coordinates, mm (Baarda's test instead of Pope's).
    """
    from spg.geometry.similarity import ScaleMode
    from spg.geometry.similarity_fit import fit_similarity

    old_table, new_table = match_ids(read_points(old, 3), read_points(new, 3))
    if sigma is not None and not (math.isfinite(sigma) and sigma > 0):
        raise InputError(f"must be a positive number of mm, got {sigma}", field="--sigma")
    fit = fit_similarity(
        old_table.values,
        new_table.values,
        source=old.stem,
        target=new.stem,
        ids=new_table.ids,
        scale=ScaleMode.FIXED if fixed_scale else ScaleMode.FREE,
        a_priori_sigma=sigma,
    )
    if apply is None:
        return TransformRun(fit)
    extra = read_points(apply, 3)
    return TransformRun(fit, fit.apply_with_std(extra.values), extra.ids)


def adjust_project(project: Path) -> BundleResult:
    """Read a PROJECT.json file and adjust its bundle (§2.2)."""
    from spg.formats.bundle import read_project
    from spg.geometry.bundle.adjust import adjust_bundle

    problem, options = read_project(project)
    return adjust_bundle(problem, options)


@dataclass(frozen=True)
class BALRun:
    """A BAL file adjusted: the result and the seconds the adjustment took (reading excluded)."""

    result: BALResult
    seconds: float


def adjust_bal_file(path: Path, out: Path | None = None) -> BALRun:
    """Read a BAL file, adjust it (:func:`~spg.geometry.bundle.bal_adjust.adjust_bal`) and write
    the adjusted problem in BAL format to ``out`` when given.
    """
    import time

    from spg.formats.bal import read_bal, write_bal
    from spg.geometry.bundle.bal_adjust import adjust_bal

    problem = read_bal(path)
    start = time.perf_counter()
    result = adjust_bal(problem)
    seconds = time.perf_counter() - start
    if out is not None:
        write_bal(out, result.problem)
    return BALRun(result, seconds)


def survey_files(
    stations: Path,
    observations: Path,
    *,
    vertical: VerticalAngle = VerticalAngle.ZENITH,
    control: Path | None = None,
    max_off_axis_deg: float = 30.0,
) -> SurveyResult:
    """Coordinate targets from theodolite angles by fictitious images (§6.2).

    Parameters
    ----------
    stations, observations : Path
        The STATIONS (``name X Y Z``, mm) and OBSERVATIONS (``station target Hz V``, degrees)
        files.
    vertical : VerticalAngle
        How the vertical angles are counted.
    control : Path, optional
        Targets of known position (``id X Y Z``, mm).
    max_off_axis_deg : float
        Directions further off a fictitious image's axis only orient the station, degrees.
    """
    from spg.formats.survey import read_observations, read_stations
    from spg.geometry.survey import adjust_survey

    if not 0.0 < max_off_axis_deg < 90.0:
        raise InputError(
            f"must lie in (0, 90) degrees, got {max_off_axis_deg}", field="--max-off-axis"
        )
    st = read_stations(stations)
    obs = read_observations(observations, vertical, {s.name for s in st})
    known = None
    if control is not None:
        table = read_points(control, 3)
        known = {n: table.values[k] for k, n in enumerate(table.ids)}
    return adjust_survey(st, obs, control=known, max_off_axis=math.radians(max_off_axis_deg))
