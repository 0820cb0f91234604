"""What a bundle adjustment is given: cameras, images, object points and image observations.

Every parameter — interior (per camera, shared by its images), exterior (per image) and object
coordinates (per point) — is in one of three states:

* **free**: an unknown of the adjustment;
* **fixed**: a known constant (listed in ``fixed``);
* **weighted**: an unknown with an a-priori standard deviation (given in ``std``); its given value
  enters as a pseudo-observation ``θ − θ0 = v`` with weight ``σ0²/σ²``.

Object points are *control* when some of their coordinates are fixed or weighted (full or partial
control, §2.2 (iii)); points whose coordinates are unknown (NaN) get provisional values by
intersection, and images without an exterior orientation by space resection (see
:mod:`spg.geometry.bundle.provisional`).

Units: mm for lengths and image coordinates, radians for angles; the a-priori standard deviations
are in the same units as their parameters.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import InputError, ShapeError
from spg.geometry.bundle.model import (
    EXTERIOR_NAMES,
    INTERIOR_NAMES,
    AdditionalParameters,
    interior_names,
)
from spg.geometry.camera import Exterior
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "BundleCamera",
    "BundleImage",
    "BundleOptions",
    "BundleProblem",
    "ObservationSet",
    "PointSet",
    "SnoopingTest",
]


class SnoopingTest(enum.Enum):
    """Which σ standardizes the residuals in data snooping (:func:`spg.geometry.snooping.snoop`)."""

    POPE_TAU = "tau"
    """The a-posteriori σ̂0 and Pope's τ distribution (default: robust to a wrong a-priori σ)."""
    BAARDA_W = "w"
    """The a-priori σ0 (``image_std``) and the normal distribution (Baarda's w-test)."""


def _check_states(
    where: str, names: tuple[str, ...], fixed: frozenset[str], std: Mapping[str, float]
) -> None:
    unknown = sorted((set(fixed) | set(std)) - set(names))
    if unknown:
        raise InputError(
            f"{where}: unknown parameter(s) {', '.join(unknown)}; known: {', '.join(names)}",
            field="fixed" if set(unknown) & set(fixed) else "std",
        )
    both = sorted(set(fixed) & set(std))
    if both:
        raise InputError(
            f"{where}: {', '.join(both)} cannot be both fixed and weighted", field="std"
        )
    for name, s in std.items():
        if not (isinstance(s, int | float) and math.isfinite(s) and s > 0):
            raise InputError(f"{where}: the std of {name} must be a positive number, got {s}")


@dataclass(frozen=True)
class BundleCamera:
    """A camera: interior orientation shared by every image taken with it.

    Parameters
    ----------
    name : str
    values : mapping of str to float
        Values of the interior parameters (:func:`~spg.geometry.bundle.model.interior_names`);
        ``c`` (signed principal distance, mm) is required, the others default to 0.
    model : AdditionalParameters, optional
        The lens corrections carried (default none).
    affinity : bool, optional
        Also carry the raster's affinity ``b1`` and shear ``b2``.
    fixed : frozenset of str, optional
        Parameters held at their values.
    std : mapping of str to float, optional
        A-priori standard deviations of weighted parameters.
    """

    name: str
    values: Mapping[str, float]
    model: AdditionalParameters = AdditionalParameters.NONE
    affinity: bool = False
    fixed: frozenset[str] = frozenset()
    std: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"camera {self.name}"
        if self.model is AdditionalParameters.EL_HAKIM and self.affinity:
            raise InputError(
                f"{where}: El-Hakim's a1 (y scale) and a7 (shear) already model the raster's "
                "affinity; do not add b1, b2 as well",
                field="affinity",
            )
        names = self.names
        unknown = sorted(set(self.values) - set(names))
        if unknown:
            raise InputError(
                f"{where}: parameter(s) {', '.join(unknown)} do not belong to the "
                f"'{self.model.value}' model{' with affinity' if self.affinity else ''}; "
                f"it has {', '.join(names)}",
                field=unknown[0],
            )
        c = self.values.get("c")
        if c is None or not math.isfinite(c) or c == 0.0:
            raise InputError(f"{where}: the principal distance c must be non-zero", field="c")
        for name, v in self.values.items():
            if not math.isfinite(v):
                raise InputError(f"{where}: {name} must be finite, got {v}", field=name)
        object.__setattr__(self, "fixed", frozenset(self.fixed))
        object.__setattr__(self, "std", dict(self.std))
        _check_states(where, names, self.fixed, self.std)

    @property
    def names(self) -> tuple[str, ...]:
        """The interior parameters this camera carries."""
        return interior_names(self.model, self.affinity)

    def row(self) -> FloatArray:
        """``(P,)`` values in the order of :data:`INTERIOR_NAMES` (0 where not carried)."""
        out = np.zeros(len(INTERIOR_NAMES))
        for name, v in self.values.items():
            out[INTERIOR_NAMES.index(name)] = v
        return out


@dataclass(frozen=True)
class BundleImage:
    """One image: its camera and its exterior orientation (Eq. 2.1-2.6).

    Parameters
    ----------
    name : str
    camera : str
        Name of the camera that took it.
    exterior : Exterior, optional
        Provisional (or, where fixed, known) exterior orientation; ``None`` to compute it by space
        resection from control points.
    fixed : frozenset of str, optional
        Exterior parameters held fixed (:data:`~spg.geometry.bundle.model.EXTERIOR_NAMES`).
    std : mapping of str to float, optional
        A-priori standard deviations of weighted exterior parameters (mm, radians).
    """

    name: str
    camera: str
    exterior: Exterior | None = None
    fixed: frozenset[str] = frozenset()
    std: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "fixed", frozenset(self.fixed))
        object.__setattr__(self, "std", dict(self.std))
        _check_states(f"image {self.name}", EXTERIOR_NAMES, self.fixed, self.std)
        if self.exterior is None and (self.fixed or self.std):
            raise InputError(
                f"image {self.name}: fixed or weighted exterior parameters need values",
                field="fixed",
            )

    def row(self) -> FloatArray:
        """``(6,)`` exterior values ``Xc, Yc, Zc, ω, κ, φ`` (NaN when not known)."""
        e = self.exterior
        if e is None:
            return np.full(6, np.nan)
        return np.array([e.Xc, e.Yc, e.Zc, e.omega, e.kappa, e.phi])


@dataclass(frozen=True)
class PointSet:
    """Object points with their control state.

    Parameters
    ----------
    names : sequence of str
        Unique point names.
    xyz : (M, 3) array_like
        Provisional or control coordinates, mm; a NaN row means "unknown, intersect it".
    fixed : (M, 3) array_like of bool, optional
        Coordinates held fixed (full or partial control).
    std : (M, 3) array_like, optional
        A-priori standard deviations of weighted coordinates, mm; NaN where not weighted.
    """

    names: tuple[str, ...]
    xyz: FloatArray
    fixed: np.ndarray
    std: FloatArray

    def __init__(
        self,
        names: tuple[str, ...] | list[str],
        xyz: ArrayLike,
        fixed: ArrayLike | None = None,
        std: ArrayLike | None = None,
    ) -> None:
        names_t = tuple(str(n) for n in names)
        m = len(names_t)
        pts = as_array(xyz, (m, 3), "xyz", finite=False)
        if np.any(np.isinf(pts)):
            raise ShapeError("xyz contains infinite values")
        fx = (
            np.zeros((m, 3), dtype=bool)
            if fixed is None
            else np.asarray(fixed, dtype=bool).reshape(m, 3)
        )
        sd = np.full((m, 3), np.nan) if std is None else as_array(std, (m, 3), "std", finite=False)
        if len(set(names_t)) != m:
            dup = sorted({n for n in names_t if names_t.count(n) > 1})
            raise InputError(f"duplicate point name(s) {', '.join(dup)}", field="points")
        weighted = np.isfinite(sd)
        if np.any(weighted & ~(sd > 0)):
            raise InputError("point std must be positive", field="std")
        if np.any(np.isinf(sd)):
            raise InputError("point std must be finite", field="std")
        both = np.flatnonzero(np.any(weighted & fx, axis=1))
        if both.size:
            raise InputError(
                f"point {names_t[both[0]]}: a coordinate cannot be both fixed and weighted",
                field="std",
            )
        missing = np.isnan(pts)
        if np.any(missing & (fx | weighted)):
            k = int(np.flatnonzero(np.any(missing & (fx | weighted), axis=1))[0])
            raise InputError(
                f"point {names_t[k]}: a fixed or weighted coordinate needs a value", field="xyz"
            )
        partial = np.any(missing, axis=1) & ~np.all(missing, axis=1)
        if np.any(partial):
            k = int(np.flatnonzero(partial)[0])
            raise InputError(
                f"point {names_t[k]}: give all three provisional coordinates or none",
                field="xyz",
            )
        for a in (pts, fx, sd):
            a.setflags(write=False)
        object.__setattr__(self, "names", names_t)
        object.__setattr__(self, "xyz", pts)
        object.__setattr__(self, "fixed", fx)
        object.__setattr__(self, "std", sd)

    def __len__(self) -> int:
        return len(self.names)

    def with_xyz(self, xyz: FloatArray) -> PointSet:
        """The same points with new coordinates."""
        return PointSet(self.names, xyz, self.fixed, self.std)


@dataclass(frozen=True)
class ObservationSet:
    """Image observations: point ``point[k]`` seen in image ``image[k]`` at ``xy[k]``.

    Parameters
    ----------
    image, point : (N,) array_like of int
        Indices into the problem's images and points.
    xy : (N, 2) array_like
        Observed image coordinates, mm.
    std : (N, 2) array_like, optional
        A-priori standard deviations, mm; NaN (or omitted) means the problem's ``image_std``.
    """

    image: np.ndarray
    point: np.ndarray
    xy: FloatArray
    std: FloatArray

    def __init__(
        self,
        image: ArrayLike,
        point: ArrayLike,
        xy: ArrayLike,
        std: ArrayLike | None = None,
    ) -> None:
        img = np.asarray(image, dtype=np.int64).ravel()
        pt = np.asarray(point, dtype=np.int64).ravel()
        n = img.size
        if pt.size != n:
            raise ShapeError(f"image and point must have the same length, got {n} and {pt.size}")
        obs = as_array(xy, (n, 2), "xy")
        sd = np.full((n, 2), np.nan) if std is None else as_array(std, (n, 2), "std", finite=False)
        given = np.isfinite(sd)
        if np.any(given & ~(sd > 0)) or np.any(np.isinf(sd)):
            raise InputError("observation std must be positive and finite", field="std")
        for a in (img, pt, obs, sd):
            a.setflags(write=False)
        object.__setattr__(self, "image", img)
        object.__setattr__(self, "point", pt)
        object.__setattr__(self, "xy", obs)
        object.__setattr__(self, "std", sd)

    def __len__(self) -> int:
        return int(self.image.size)


@dataclass(frozen=True)
class BundleOptions:
    """How to run the adjustment.

    Parameters
    ----------
    max_iterations : int
        Most solutions of the normal equations (Gauss-Newton and damped ones together).
    threshold : float
        Convergence when an undamped step lowers ``vᵀPv`` by less than this fraction of it.
    image_std : float
        A-priori standard deviation σ0 of an image coordinate of unit weight, mm: observations
        without their own std get weight 1, weighted parameters ``σ0²/σ²``.  σ̂0 estimates it.
    alpha : float
        Significance level α0 of the data-snooping test of one coordinate (two-sided).
    snooping : SnoopingTest
        Standardize residuals with σ̂0 (Pope's τ) or with ``image_std`` (Baarda's w).
    covariance : bool
        Compute standard deviations, correlations, ellipsoids and data snooping (default); off
        gives only the estimates, residuals and σ̂0.
    max_condition : float
        Largest accepted condition number of the equilibrated reduced normal matrix; beyond it
        the datum or the geometry is reported as defective.
    blas_threads : int or None
        Threads the BLAS may use during the adjustment (pinned with threadpoolctl, restored
        afterwards); 1 by default, which is fastest for the many small products of the
        partitioned normals and keeps the time steady on a shared machine.  ``None`` leaves the
        BLAS as it is.
    """

    max_iterations: int = 50
    threshold: float = 1e-8
    image_std: float = 1e-3
    alpha: float = 0.001
    snooping: SnoopingTest = SnoopingTest.POPE_TAU
    covariance: bool = True
    max_condition: float = 1e12
    blas_threads: int | None = 1

    def __post_init__(self) -> None:
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 1):
            raise InputError(
                f"must be a positive integer, got {self.max_iterations}", field="max_iterations"
            )
        if not (math.isfinite(self.threshold) and 0 < self.threshold < 1):
            raise InputError(f"must lie in (0, 1), got {self.threshold}", field="threshold")
        if not (math.isfinite(self.image_std) and self.image_std > 0):
            raise InputError(f"must be positive, got {self.image_std}", field="image_std")
        if not 0 < self.alpha < 1:
            raise InputError(f"must lie in (0, 1), got {self.alpha}", field="alpha")
        if not self.max_condition > 1:
            raise InputError(f"must exceed 1, got {self.max_condition}", field="max_condition")
        if self.blas_threads is not None and not (
            isinstance(self.blas_threads, int)
            and not isinstance(self.blas_threads, bool)
            and self.blas_threads >= 1
        ):
            raise InputError(
                f"must be a positive integer or null, got {self.blas_threads!r}",
                field="blas_threads",
            )


@dataclass(frozen=True)
class BundleProblem:
    """A complete bundle adjustment problem (§2.2).

    Parameters
    ----------
    cameras : tuple of BundleCamera
    images : tuple of BundleImage
    points : PointSet
    observations : ObservationSet

    Raises
    ------
    InputError
        Duplicate names, an image naming an unknown camera, an observation index out of range,
        or the same point observed twice in one image.
    """

    cameras: tuple[BundleCamera, ...]
    images: tuple[BundleImage, ...]
    points: PointSet
    observations: ObservationSet

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        object.__setattr__(self, "images", tuple(self.images))
        for kind, items in (("camera", self.cameras), ("image", self.images)):
            names = [i.name for i in items]
            if len(set(names)) != len(names):
                dup = sorted({n for n in names if names.count(n) > 1})
                raise InputError(f"duplicate {kind} name(s) {', '.join(dup)}", field=kind + "s")
        if not self.cameras or not self.images:
            raise InputError("a bundle needs at least one camera and one image", field="images")
        cams = {c.name for c in self.cameras}
        for im in self.images:
            if im.camera not in cams:
                raise InputError(f"image {im.name}: no camera named {im.camera}", field="camera")
        obs = self.observations
        if len(obs) == 0:
            raise InputError("there are no observations", field="observations")
        if obs.image.min() < 0 or obs.image.max() >= len(self.images):
            raise InputError("observation image index out of range", field="observations")
        if obs.point.min() < 0 or obs.point.max() >= len(self.points):
            raise InputError("observation point index out of range", field="observations")
        key = obs.image * len(self.points) + obs.point
        uniq, counts = np.unique(key, return_counts=True)
        if np.any(counts > 1):
            k = int(uniq[np.argmax(counts > 1)])
            raise InputError(
                f"point {self.points.names[k % len(self.points)]} is observed more than once in "
                f"image {self.images[k // len(self.points)].name}",
                field="observations",
            )

    @property
    def camera_index(self) -> np.ndarray:
        """``(n_images,)`` index of each image's camera."""
        index = {c.name: i for i, c in enumerate(self.cameras)}
        return np.array([index[im.camera] for im in self.images], dtype=np.int64)

    def interior_rows(self) -> FloatArray:
        """``(n_cameras, P)`` interior values (:data:`INTERIOR_NAMES`)."""
        return np.array([c.row() for c in self.cameras])

    def exterior_rows(self) -> FloatArray:
        """``(n_images, 6)`` exterior values (NaN rows for images without them)."""
        return np.array([im.row() for im in self.images])

    def replace(
        self,
        *,
        images: tuple[BundleImage, ...] | None = None,
        points: PointSet | None = None,
    ) -> BundleProblem:
        """A copy with new images and/or points (used for provisional values)."""
        return BundleProblem(
            self.cameras,
            self.images if images is None else images,
            self.points if points is None else points,
            self.observations,
        )
