"""The control-frame survey: theodolite angles adjusted as fictitious images (§6.2, Brown 1985).

A theodolite at a station of known position measures, to each target, a horizontal direction
``Hz`` (read clockwise on the horizontal circle, whose zero is arbitrary) and a vertical angle
(zenith angle ``V`` from the vertical, or an elevation above the horizon).  In the levelled
instrument frame (Y up, like the laboratory frame of the control frame) the direction to the
target is::

    d = (sin V·cos Hz,  cos V,  sin V·sin Hz)

so ``Hz`` turns from +X towards +Z, which is clockwise seen from above in a right-handed frame
with Y up.

Each station becomes one *fictitious image*: the directions are projected onto an image plane at
the fictitious principal distance ``F = 206.265 mm`` perpendicular to the mean direction of the
station's targets, so that one second of arc is about one micrometre on the image
(``F·1″ = 0.99999 µm``).  The bundle adjustment
(:func:`spg.geometry.bundle.adjust.adjust_bundle`) then
treats, as the thesis did, the perspective centres (station positions) and the interior
orientation as fixed and the three rotation angles of every fictitious image as unknown, with all
observations of equal weight; the targets are the unknown object points.

Provisional orientations come from sightings of points of known position (other stations — the
thesis measured horizontal angles between the pillars — or control targets): their azimuths give
each station's circle zero.  Directions far from the image axis (more than ``max_off_axis``,
typically such back-sights) are used for that provisional orientation only: on a fictitious image
the scale grows as ``1/cos²`` off axis, which would distort the equal weights.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import InputError
from spg.geometry.bundle.adjust import adjust_bundle
from spg.geometry.bundle.problem import (
    BundleCamera,
    BundleImage,
    BundleOptions,
    BundleProblem,
    ObservationSet,
    PointSet,
)
from spg.geometry.bundle.result import BundleResult
from spg.geometry.camera import Exterior
from spg.geometry.choices import VerticalAngle
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "ARCSEC",
    "FICTITIOUS_PRINCIPAL_DISTANCE",
    "FictitiousImages",
    "Station",
    "SurveyResult",
    "TheodoliteObservations",
    "VerticalAngle",
    "adjust_survey",
    "fictitious_images",
    "instrument_directions",
]

#: The fictitious principal distance, mm: one second of arc is about 1 µm on the image (§6.2).
FICTITIOUS_PRINCIPAL_DISTANCE = 206.265
#: One second of arc in radians.
ARCSEC = math.pi / (180.0 * 3600.0)


@dataclass(frozen=True)
class Station:
    """A theodolite station: its name and the position of its instrument centre (mm)."""

    name: str
    position: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", as_array(self.position, (3,), "position"))


@dataclass(frozen=True)
class TheodoliteObservations:
    """Directions measured from stations to targets.

    Parameters
    ----------
    station, target : sequence of str
        Station and target name of each observation.
    horizontal : (N,) array_like
        Horizontal circle readings, radians.
    vertical : (N,) array_like
        Zenith angles, radians (convert elevations with :meth:`from_elevation`).
    """

    station: tuple[str, ...]
    target: tuple[str, ...]
    horizontal: FloatArray
    vertical: FloatArray

    def __init__(
        self,
        station: Sequence[str],
        target: Sequence[str],
        horizontal: ArrayLike,
        vertical: ArrayLike,
        kind: VerticalAngle = VerticalAngle.ZENITH,
    ) -> None:
        st, tg = tuple(station), tuple(target)
        n = len(st)
        if len(tg) != n:
            raise InputError("station and target must have the same length", field="target")
        hz = as_array(horizontal, (n,), "horizontal")
        v = as_array(vertical, (n,), "vertical")
        if kind is VerticalAngle.ELEVATION:
            v = np.pi / 2 - v
        if np.any((v <= 0) | (v >= np.pi)):
            raise InputError(
                "a zenith angle must lie strictly between 0° and 180°", field="vertical"
            )
        pairs = set()
        for s, t in zip(st, tg, strict=True):
            if s == t:
                raise InputError(f"station {s} cannot observe itself", field="target")
            if (s, t) in pairs:
                raise InputError(f"{t} is observed twice from station {s}", field="target")
            pairs.add((s, t))
        hz.setflags(write=False)
        v.setflags(write=False)
        object.__setattr__(self, "station", st)
        object.__setattr__(self, "target", tg)
        object.__setattr__(self, "horizontal", hz)
        object.__setattr__(self, "vertical", v)

    def __len__(self) -> int:
        return len(self.station)


def instrument_directions(horizontal: FloatArray, zenith: FloatArray) -> FloatArray:
    """Unit directions ``(N, 3)`` in the levelled instrument frame (see the module notes)."""
    s = np.sin(zenith)
    return np.column_stack([s * np.cos(horizontal), np.cos(zenith), s * np.sin(horizontal)])


def _circle_rotation(alpha: float) -> FloatArray:
    """``M`` with ``d_world = M·d_instrument`` for a circle zero turned by ``alpha``."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([[ca, 0.0, -sa], [0.0, 1.0, 0.0], [sa, 0.0, ca]])


def _image_rotation(axis: FloatArray) -> FloatArray:
    """Rows x', y', z' of a fictitious image looking along ``axis`` (instrument frame)."""
    z = -axis / np.linalg.norm(axis)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    y = up - (up @ z) * z
    y /= np.linalg.norm(y)
    return np.vstack([np.cross(y, z), y, z])


@dataclass(frozen=True)
class FictitiousImages:
    """The survey as a bundle problem.

    Attributes
    ----------
    problem : BundleProblem
        One fixed camera (``c = −F``), one image per station (centre fixed, angles free), the
        targets as unknown points (coordinates to be intersected) and the stations and control
        targets as fixed points.
    targets : tuple of str
        The names of the unknown targets.
    orientation_only : tuple of (str, str)
        ``(station, target)`` sightings used only for the provisional orientation.
    circle_zero : dict of str to float
        Provisional azimuth of each station's circle zero, radians.
    """

    problem: BundleProblem
    targets: tuple[str, ...]
    orientation_only: tuple[tuple[str, str], ...]
    circle_zero: dict[str, float]


def fictitious_images(
    stations: Sequence[Station],
    observations: TheodoliteObservations,
    *,
    control: Mapping[str, ArrayLike] | None = None,
    max_off_axis: float = math.radians(30.0),
) -> FictitiousImages:
    """Convert theodolite observations into fictitious images (§6.2).

    Parameters
    ----------
    stations : sequence of Station
        At least two, at known positions (mm).
    observations : TheodoliteObservations
    control : mapping of str to (3,) array_like, optional
        Targets of known position (mm), held fixed; they also orient the stations.
    max_off_axis : float, optional
        Directions further than this from a fictitious image's axis (radians) are used for the
        provisional orientation only.

    Returns
    -------
    FictitiousImages

    Raises
    ------
    InputError
        An observation from an unknown station, a station without observations, or a station that
        sights no point of known position (its circle zero cannot be found).
    """
    st_index = {s.name: i for i, s in enumerate(stations)}
    if len(st_index) != len(stations):
        raise InputError("duplicate station names", field="station")
    if len(stations) < 2:
        raise InputError("a survey needs at least two stations", field="station")
    known: dict[str, FloatArray] = {s.name: s.position for s in stations}
    for name, xyz in (control or {}).items():
        if name in known:
            raise InputError(f"control target {name} has a station's name", field="control")
        known[name] = as_array(xyz, (3,), f"control {name}")
    bad = sorted({s for s in observations.station if s not in st_index})
    if bad:
        raise InputError(f"observations from unknown station(s) {', '.join(bad)}", field="station")
    d_inst = instrument_directions(observations.horizontal, observations.vertical)
    obs_station = np.array([st_index[s] for s in observations.station], dtype=np.int64)

    images = []
    circle_zero: dict[str, float] = {}
    keep = np.zeros(len(observations), dtype=bool)
    xy = np.zeros((len(observations), 2))
    for j, st in enumerate(stations):
        rows = np.flatnonzero(obs_station == j)
        if rows.size == 0:
            raise InputError(f"station {st.name} has no observations", field="station")
        # The circle zero from the azimuths of the points of known position.
        offsets = []
        for k in rows:
            t = observations.target[k]
            if t in known:
                w = known[t] - st.position
                offsets.append(math.atan2(w[2], w[0]) - float(observations.horizontal[k]))
        if not offsets:
            raise InputError(
                f"station {st.name} sights no other station or control target: its horizontal "
                "circle cannot be oriented",
                field="station",
            )
        alpha = math.atan2(float(np.mean(np.sin(offsets))), float(np.mean(np.cos(offsets))))
        circle_zero[st.name] = alpha
        unknown_rows = [k for k in rows if observations.target[k] not in known]
        axis_rows = unknown_rows if unknown_rows else list(rows)
        axis = d_inst[axis_rows].mean(axis=0)
        R0 = _image_rotation(axis)
        q = d_inst[rows] @ R0.T
        off_axis = np.arccos(np.clip(-q[:, 2], -1.0, 1.0))
        inside = off_axis <= max_off_axis
        keep[rows[inside]] = True
        c = -FICTITIOUS_PRINCIPAL_DISTANCE
        xy[rows[inside]] = c * q[inside, :2] / q[inside, 2:3]
        R = R0 @ _circle_rotation(alpha).T  # world → fictitious camera
        images.append(
            BundleImage(
                st.name,
                "theodolite",
                Exterior.from_matrix(st.position, R),
                fixed=frozenset({"Xc", "Yc", "Zc"}),
            )
        )
    targets = sorted({observations.target[k] for k in np.flatnonzero(keep)} - set(known))
    fixed_names = sorted({observations.target[k] for k in np.flatnonzero(keep)} & set(known))
    names = targets + fixed_names
    xyz = np.full((len(names), 3), np.nan)
    fixed = np.zeros((len(names), 3), dtype=bool)
    for i, n in enumerate(fixed_names, start=len(targets)):
        xyz[i] = known[n]
        fixed[i] = True
    p_index = {n: i for i, n in enumerate(names)}
    kept = np.flatnonzero(keep)
    obs = ObservationSet(
        obs_station[kept], [p_index[observations.target[int(i)]] for i in kept], xy[kept]
    )
    camera = BundleCamera(
        "theodolite",
        {"c": -FICTITIOUS_PRINCIPAL_DISTANCE},
        fixed=frozenset({"c", "xp", "yp"}),
    )
    problem = BundleProblem((camera,), tuple(images), PointSet(names, xyz, fixed), obs)
    only = tuple((observations.station[i], observations.target[i]) for i in np.flatnonzero(~keep))
    return FictitiousImages(problem, tuple(targets), only, circle_zero)


@dataclass(frozen=True)
class SurveyResult:
    """The adjusted control-frame survey.

    Attributes
    ----------
    bundle : BundleResult
        The fictitious-image bundle adjustment.
    targets : tuple of str
        The surveyed (unknown) targets.
    xyz, std : (T, 3) ndarray
        Their coordinates and standard deviations, mm.
    sigma0_arcsec : float
        σ̂0 expressed in seconds of arc (σ̂0 / (F·1″)).
    orientation_only : tuple of (str, str)
        Sightings used for the provisional orientation only.
    """

    bundle: BundleResult
    targets: tuple[str, ...]
    xyz: FloatArray
    std: FloatArray
    sigma0_arcsec: float
    orientation_only: tuple[tuple[str, str], ...]


def adjust_survey(
    stations: Sequence[Station],
    observations: TheodoliteObservations,
    *,
    control: Mapping[str, ArrayLike] | None = None,
    options: BundleOptions | None = None,
    max_off_axis: float = math.radians(30.0),
) -> SurveyResult:
    """Coordinate targets from theodolite angles by a fictitious-image bundle (§6.2).

    Parameters
    ----------
    stations, observations, control, max_off_axis
        As for :func:`fictitious_images`.
    options : BundleOptions, optional
        Adjustment options; by default ``image_std`` is one second of arc on the fictitious image.

    Returns
    -------
    SurveyResult
    """
    if options is None:
        options = BundleOptions(image_std=FICTITIOUS_PRINCIPAL_DISTANCE * ARCSEC)
    fict = fictitious_images(stations, observations, control=control, max_off_axis=max_off_axis)
    result = adjust_bundle(fict.problem, options)
    idx = [result.points.index(t) for t in fict.targets]
    xyz = np.array(result.points.xyz[idx])
    std = np.array(result.points.std[idx])
    xyz.setflags(write=False)
    std.setflags(write=False)
    return SurveyResult(
        bundle=result,
        targets=fict.targets,
        xyz=xyz,
        std=std,
        sigma0_arcsec=result.sigma0 / (FICTITIOUS_PRINCIPAL_DISTANCE * ARCSEC),
        orientation_only=fict.orientation_only,
    )
