"""Which targets a camera sees: in front, inside the image, facing it, not hidden by the head.

Retro-reflective tape returns light towards the source over a limited angle: beyond about 70° of
incidence a target is too dim and too foreshortened (a 9 mm target becomes a 3 mm sliver) to be
centred (§6.3), so a target counts as visible when the angle between its normal and the direction
to the camera is at most ``max_incidence_deg``.  The room is designed so that the targets a
station must see are within about 62° of incidence, leaving a margin for chair moves.
Occlusion is tested against ellipsoids (the head).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import InputError
from spg.geometry.camera import Camera
from spg.geometry.frames import RigidTransform
from spg.geometry.validate import FloatArray, as_array
from spg.room.elements import TargetSet

__all__ = ["DEFAULT_MAX_INCIDENCE_DEG", "Ellipsoid", "incidence_deg", "visible"]

DEFAULT_MAX_INCIDENCE_DEG = 70.0


@dataclass(frozen=True)
class Ellipsoid:
    """A solid ellipsoid ``|diag(1/s)·Rᵀ·(p − c)| ≤ 1`` in some frame.

    Parameters
    ----------
    frame : str
    centre : (3,) array_like
        Centre, mm.
    semi_axes : (3,) array_like
        Semi-axis lengths along the columns of ``axes``, mm.
    axes : (3, 3) array_like
        Columns are the principal directions (a rotation matrix).
    """

    frame: str
    centre: FloatArray
    semi_axes: FloatArray
    axes: FloatArray

    def __post_init__(self) -> None:
        c = as_array(self.centre, (3,), "centre").copy()
        s = as_array(self.semi_axes, (3,), "semi_axes").copy()
        A = as_array(self.axes, (3, 3), "axes").copy()
        if np.any(s <= 0):
            raise InputError("semi-axes must be positive", field="semi_axes")
        if not np.allclose(A.T @ A, np.eye(3), atol=1e-7):
            raise InputError("axes must be orthonormal", field="axes")
        for a in (c, s, A):
            a.setflags(write=False)
        object.__setattr__(self, "centre", c)
        object.__setattr__(self, "semi_axes", s)
        object.__setattr__(self, "axes", A)

    def transformed(self, transform: RigidTransform) -> Ellipsoid:
        """The ellipsoid in ``transform.target``."""
        if transform.source != self.frame:
            raise InputError(f"{transform.name} cannot map an ellipsoid in frame '{self.frame}'")
        return Ellipsoid(
            transform.target,
            transform.apply(self.centre[None])[0],
            self.semi_axes,
            transform.rotation @ self.axes,
        )

    def _normalised(self, points: FloatArray) -> FloatArray:
        return ((points - self.centre) @ self.axes) / self.semi_axes

    def surface_point(self, direction: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Where the ray from the centre along ``direction`` leaves the surface, and the normal.

        Returns
        -------
        point, normal : (3,) ndarray
            Surface point (mm) and outward unit normal.
        """
        d = as_array(direction, (3,), "direction")
        local = (self.axes.T @ d) / self.semi_axes
        scale = 1.0 / np.linalg.norm(local)
        point = self.centre + scale * d
        grad = self.axes @ ((self.axes.T @ (point - self.centre)) / self.semi_axes**2)
        return point, grad / np.linalg.norm(grad)

    def exit_point(self, origin: ArrayLike, direction: ArrayLike) -> FloatArray:
        """``(3,)`` point where the ray from ``origin`` (inside) along ``direction`` leaves.

        Raises
        ------
        InputError
            When ``origin`` is not inside the solid.
        """
        o = as_array(origin, (3,), "origin")
        d = as_array(direction, (3,), "direction")
        q0 = self._normalised(o[None])[0]
        qd = (self.axes.T @ d) / self.semi_axes
        c = float(q0 @ q0) - 1.0
        if c >= 0:
            raise InputError("the ray must start inside the ellipsoid", field="origin")
        a, b = float(qd @ qd), float(q0 @ qd)
        t = (-b + np.sqrt(b * b - a * c)) / a
        return o + t * d

    def blocks(
        self, points: ArrayLike, viewpoint: ArrayLike, clearance_mm: float = 1.0
    ) -> np.ndarray:
        """Boolean ``(N,)``: whether the solid hides ``points`` from ``viewpoint``.

        The segment ``p + t·(v − p)`` is tested for ``t`` in ``(ε, 1)``, ``ε`` equivalent to
        ``clearance_mm`` along the segment, so a target on the surface does not hide itself.
        """
        p = as_array(points, (None, 3), "points")
        v = as_array(viewpoint, (3,), "viewpoint")
        q0 = self._normalised(p)
        d = self._normalised(v[None]) - q0  # the segment direction in normalised space
        a = np.einsum("ij,ij->i", d, d)
        b = np.einsum("ij,ij->i", q0, d)
        c = np.einsum("ij,ij->i", q0, q0) - 1.0
        disc = b * b - a * c
        hit = disc > 0
        root = np.sqrt(np.where(hit, disc, 0.0))
        t1 = (-b - root) / a
        t2 = (-b + root) / a
        eps = clearance_mm / np.linalg.norm(v - p, axis=1)
        # Hidden when the solid's interval [t1, t2] along the segment overlaps (ε, 1).
        inside = (t2 > eps) & (t1 < 1.0)
        return hit & inside


def incidence_deg(camera: Camera, targets: TargetSet) -> FloatArray:
    """``(N,)`` angle between each target's normal and the direction to the camera, degrees."""
    to_camera = camera.exterior.centre - targets.points
    to_camera /= np.linalg.norm(to_camera, axis=1, keepdims=True)
    cosines = np.clip(np.einsum("ij,ij->i", to_camera, targets.normals), -1.0, 1.0)
    return np.degrees(np.arccos(cosines))


def visible(
    camera: Camera,
    targets: TargetSet,
    *,
    max_incidence_deg: float = DEFAULT_MAX_INCIDENCE_DEG,
    occluders: Sequence[Ellipsoid] = (),
    margin_px: float = 4.0,
) -> np.ndarray:
    """Boolean ``(N,)``: which targets ``camera`` sees (targets and occluders in its frame).

    Parameters
    ----------
    camera : Camera
        Must carry its pixel geometry.
    targets : TargetSet
        Targets in the camera's object frame (the beam frame for room cameras).
    max_incidence_deg : float
        Largest angle between normal and line of sight at which a target still counts.
    occluders : sequence of Ellipsoid
        Solids that hide what lies behind them (same frame as the targets).
    margin_px : float
        A target's centre must lie this far inside the image border.
    """
    if camera.pixel is None:
        raise InputError("visibility needs a camera with pixel geometry", field="pixel")
    for occ in occluders:
        if occ.frame != targets.frame:
            raise InputError(f"occluder in frame '{occ.frame}', targets in '{targets.frame}'")
    if len(targets) == 0:
        return np.zeros(0, dtype=bool)
    ok = camera.in_front(targets.points)
    ok &= incidence_deg(camera, targets) <= max_incidence_deg
    px = camera.project_pixel(targets.points)
    ok &= camera.pixel.contains(np.nan_to_num(px, nan=-1e9), margin=margin_px)
    for occ in occluders:
        ok &= ~occ.blocks(targets.points, camera.exterior.centre)
    return ok
