"""The 7-parameter similarity transform between two coordinate frames (Eq. 8.1-8.2).

``new = t + s·R·old`` (Eq. 8.1), e.g. ``beam = t + s·R·scan`` maps the CT scan coordinates of
the reference targets, the tumour and the entry point into the beam frame (§8.4.2).  With both
point sets reduced to their centroids the translation drops out (Eq. 8.2):
``new⁰ = s·R·old⁰``.

The closed form
---------------
:func:`similarity_closed_form` (Umeyama, 1991, doi:10.1109/34.88573; Horn, 1987): the SVD of the
cross-covariance of the reduced points gives the least-squares rotation (a proper one, det +1,
:func:`~spg.geometry.rotation.proper_rotation`) and scale, with no statistics.  The adjustment
with standard deviations and data snooping is :func:`spg.geometry.similarity_fit.fit_similarity`.

Frames
------
Every :class:`Similarity` carries its ``source`` and ``target`` frame; composing transforms whose
frames do not chain raises :class:`FrameMismatch`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.rotation import (
    det3,
    proper_rotation,
    rodrigues_from_matrix,
)
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "FrameMismatch",
    "ScaleMode",
    "Similarity",
    "TransformView",
    "held_scale",
    "point_pairs",
    "similarity_closed_form",
    "umeyama",
]

_I3 = np.eye(3)
_I3.setflags(write=False)


class FrameMismatch(InputError):
    """Two transforms (or a transform and points) do not share the frame they must share."""


class ScaleMode(enum.Enum):
    """Whether the scale factor is an unknown (Eq. 8.1) or held at a given value (Fig. 9.5)."""

    FREE = "free"
    FIXED = "fixed"


# ---------------------------------------------------------------------------------------------
# the transform itself


@dataclass(frozen=True)
class Similarity:
    """``new = t + s·R·old`` from frame ``source`` to frame ``target`` (Eq. 8.1).

    Parameters
    ----------
    scale : float
        ``s`` (dimensionless, positive).
    rotation : (3, 3) array_like
        ``R``, a proper rotation.
    translation : (3,) array_like
        ``t`` in mm of the target frame.
    source, target : str
        Frame names, e.g. ``"scan"`` and ``"beam"`` for ``beam_from_scan``.
    """

    scale: float
    rotation: FloatArray
    translation: FloatArray
    source: str
    target: str

    def __post_init__(self) -> None:
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise InputError(f"must be positive and finite, got {self.scale}", field="scale")
        R = as_array(self.rotation, (3, 3), "rotation").copy()
        if float(np.abs(R @ R.T - _I3).max()) > 1e-9 or det3(R) < 0:
            raise InputError("must be a proper rotation matrix", field="rotation")
        t = as_array(self.translation, (3,), "translation").copy()
        R.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "scale", float(self.scale))

    @classmethod
    def identity(cls, frame: str) -> Similarity:
        """The identity of ``frame``."""
        return cls(1.0, np.eye(3), np.zeros(3), frame, frame)

    @property
    def name(self) -> str:
        """``"<target>_from_<source>"``."""
        return f"{self.target}_from_{self.source}"

    @property
    def rodrigues(self) -> FloatArray:
        """Thompson's Rodrigues parameters (a, b, c) of ``R`` (infinite at 180°: raises)."""
        return rodrigues_from_matrix(self.rotation)

    def apply(self, points: ArrayLike) -> FloatArray:
        """Transform ``(N, 3)`` points (mm, source frame) into the target frame."""
        p = as_array(points, (None, 3), "points")
        return self.translation + self.scale * (p @ self.rotation.T)

    def inverse(self) -> Similarity:
        """``old = R⁻¹·(new − t)/s``: the transform from ``target`` back to ``source``."""
        Rt = self.rotation.T
        s = 1.0 / self.scale
        return Similarity(s, Rt, -s * (Rt @ self.translation), self.target, self.source)

    def compose(self, first: Similarity) -> Similarity:
        """``self ∘ first``: apply ``first``, then ``self``.

        Raises
        ------
        FrameMismatch
            Unless ``first.target == self.source``.
        """
        if first.target != self.source:
            raise FrameMismatch(
                f"cannot apply {self.name} after {first.name}: {first.target!r} is not "
                f"{self.source!r}"
            )
        return Similarity(
            self.scale * first.scale,
            self.rotation @ first.rotation,
            self.translation + self.scale * (self.rotation @ first.translation),
            first.source,
            self.target,
        )

    def __matmul__(self, first: Similarity) -> Similarity:
        """``beam_from_room @ room_from_scan`` is ``beam_from_scan`` (see :meth:`compose`)."""
        return self.compose(first)

    def as_matrix(self) -> FloatArray:
        """The 4×4 homogeneous matrix acting on column vectors."""
        M = np.eye(4)
        M[:3, :3] = self.scale * self.rotation
        M[:3, 3] = self.translation
        return M


class TransformView:
    """What every fit result that carries a :class:`Similarity` offers of it.

    A mixin of the frozen fit results (:class:`spg.geometry.similarity_fit.SimilarityFit`,
    :class:`spg.identify.pattern.NamingFit`): the transform is their field ``transform``; these
    are views on it, not copies.
    """

    transform: Similarity

    @property
    def scale(self) -> float:
        """``s``."""
        return self.transform.scale

    @property
    def rotation(self) -> FloatArray:
        """``R`` (3, 3), proper: det = +1."""
        return self.transform.rotation

    @property
    def translation(self) -> FloatArray:
        """``t`` (3,), mm: ``new = t + s·R·old``."""
        return self.transform.translation

    @property
    def source(self) -> str:
        """The frame of the old coordinates."""
        return self.transform.source

    @property
    def target(self) -> str:
        """The frame of the new coordinates."""
        return self.transform.target

    def apply(self, points: ArrayLike) -> FloatArray:
        """Transform ``(N, 3)`` points from the source into the target frame, mm."""
        return self.transform.apply(points)


# ---------------------------------------------------------------------------------------------
# closed form


def point_pairs(old: ArrayLike, new: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``old`` and ``new`` as two ``(N, 3)`` arrays of the same length, N ≥ 3.

    Raises
    ------
    ShapeError
        When they are not ``(N, 3)`` and ``(N, 3)``.
    DegenerateGeometry
        With fewer than three points.
    """
    a = as_array(old, (None, 3), "old")
    b = as_array(new, (a.shape[0], 3), "new")
    if a.shape[0] < 3:
        raise DegenerateGeometry(f"a similarity transform needs at least 3 points, got {len(a)}")
    return a, b


def umeyama(
    old0: FloatArray, new0: FloatArray, fixed_scale: float | None
) -> tuple[float, FloatArray]:
    """Scale and proper rotation of ``new⁰ ≈ s·R·old⁰`` (reduced coordinates), Umeyama (1991)."""
    n = old0.shape[0]
    cross = new0.T @ old0 / n
    R, D, sign = proper_rotation(cross)
    var_old = float(np.einsum("ij,ij->", old0, old0)) / n
    # Collinear points leave the rotation about their line undetermined: two singular values
    # vanish.  (Coplanar points are fine: the sign fix picks the proper rotation.)
    if var_old <= 0 or D[1] <= 1e-12 * max(D[0], 1e-300):
        raise DegenerateGeometry(
            "the points are collinear (or coincide): the rotation about their line is undetermined"
        )
    if fixed_scale is not None:
        return fixed_scale, R
    s = float(D[0] + D[1] + sign * D[2]) / var_old
    if not s > 0:
        raise DegenerateGeometry("the closed-form scale is not positive: the point sets disagree")
    return s, R


def similarity_closed_form(
    old: ArrayLike,
    new: ArrayLike,
    *,
    source: str,
    target: str,
    scale: ScaleMode = ScaleMode.FREE,
    fixed_scale: float = 1.0,
) -> Similarity:
    """The non-iterative least-squares similarity ``new ≈ t + s·R·old`` (§8.5, Umeyama 1991).

    One SVD, no statistics.  It is the exact least-squares solution for unit weights on the new
    coordinates (the same estimate as :func:`spg.geometry.similarity_fit.fit_similarity`, which
    starts from it).

    Parameters
    ----------
    old : (N, 3) array_like
        Points in the source frame, mm (N ≥ 3, not collinear).
    new : (N, 3) array_like
        The same points in the target frame, mm.
    source, target : str
        Frame names.
    scale : ScaleMode, optional
        FREE (default) or FIXED at ``fixed_scale``.
    fixed_scale : float, optional
        The scale used when ``scale`` is FIXED.

    Returns
    -------
    Similarity

    Raises
    ------
    DegenerateGeometry
        Fewer than 3 points, or collinear points.
    """
    a, b = point_pairs(old, new)
    fixed = held_scale(scale, fixed_scale)
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    s, R = umeyama(a - ca, b - cb, fixed)
    return Similarity(s, R, cb - s * (R @ ca), source, target)


def held_scale(scale: ScaleMode, fixed_scale: float) -> float | None:
    """The scale held fixed (``None`` when FREE), checked to be positive and finite."""
    if not isinstance(scale, ScaleMode):
        raise InputError(f"must be a ScaleMode, got {scale!r}", field="scale")
    if scale is ScaleMode.FREE:
        return None
    if not (math.isfinite(fixed_scale) and fixed_scale > 0):
        raise InputError(f"must be positive and finite, got {fixed_scale}", field="fixed_scale")
    return float(fixed_scale)
