"""The image of a circular target: the perspective ellipse of a disc (§6.3) and its centre bias.

A disc of radius r, centre P and unit normal n lies in a plane; with an orthonormal basis
(u, v) of that plane, its points are ``X = P + r·(a·u + b·v)`` with ``a² + b² ≤ 1``.  The
collinearity camera (Eq. 2.11-2.12) maps the plane to ideal reduced image coordinates
``x̄ = c·R1/R3, ȳ = c·R2/R3`` by the homography::

    [x̄, ȳ, 1]ᵀ ≅ H·[a, b, 1]ᵀ,      H = diag(c, c, 1) · R · [r·u, r·v, P − Xc]

so the disc's outline is the conic ``C = H⁻ᵀ·diag(1, 1, −1)·H⁻¹`` (an ellipse), inside where
``[x̄, ȳ, 1]·C·[x̄, ȳ, 1]ᵀ < 0``.  Lens distortion (Eq. 2.45) then bends it slightly; the renderer
applies it exactly (:mod:`spg.imaging.synth`).

The centre of that ellipse is *not* the image of the disc's centre: perspective shifts it
towards the near side of a tilted disc.  For a disc at distance d on the optical axis, tilted
by θ from facing the camera, the shift is

    e ≈ c·r²·sin(2θ) / (2·d²)       (image mm; exact: −c·r²·sinθ·cosθ / (d² − r²·sin²θ))

which for the thesis' 8 mm targets at 3 m through a 13 mm lens, tilted 45°, is 1.2·10⁻⁵ mm:
about 0.001 pixel — negligible beside the 0.01 px centring goal, but computed exactly here so
that the synthetic truth carries no approximation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import DegenerateGeometry
from spg.geometry.camera import Camera
from spg.geometry.validate import FloatArray, as_array

__all__ = ["DiscConics", "disc_conics", "ellipse_centre_px", "plane_basis", "tilt_bias_mm"]


@dataclass(frozen=True)
class DiscConics:
    """Perspective images of K discs in ideal reduced image coordinates (mm).

    Attributes
    ----------
    homography : (K, 3, 3)
        H of the module notes: unit-disc coordinates ``(a, b, 1)`` → ideal reduced image.
    conic : (K, 3, 3)
        The outline conic C (negative inside), normalised to unit Frobenius norm.
    centre : (K, 2)
        Centre of each ellipse, ideal reduced mm.
    projected : (K, 2)
        Ideal reduced image of each disc's centre, mm.
    """

    homography: FloatArray
    conic: FloatArray
    centre: FloatArray
    projected: FloatArray


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.column_stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ]
    )


def plane_basis(normals: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Orthonormal ``(u, v)``, each ``(K, 3)``, spanning the planes with the given unit normals."""
    n = as_array(normals, (None, 3), "normals")
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    helper = np.where(np.abs(n[:, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = _cross(n, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, _cross(n, u)


def disc_conics(
    camera: Camera,
    centres: ArrayLike,
    normals: ArrayLike,
    diameters: ArrayLike,
    *,
    basis: tuple[FloatArray, FloatArray] | None = None,
) -> DiscConics:
    """The ellipse each disc projects to (see the module notes).

    Parameters
    ----------
    camera : Camera
    centres : (K, 3) array_like
        Disc centres, object mm.
    normals : (K, 3) array_like
        Unit normals (need not face the camera; a disc seen edge-on is degenerate).
    diameters : (K,) array_like
        Disc diameters, mm.
    basis : ((K, 3), (K, 3)), optional
        The planes' ``(u, v)`` from :func:`plane_basis`, when the caller has them already.

    Raises
    ------
    DegenerateGeometry
        When a disc is seen exactly edge-on or passes through the perspective centre.
    """
    p = as_array(centres, (None, 3), "centres")
    k = p.shape[0]
    n = as_array(normals, (k, 3), "normals")
    d = as_array(diameters, (k,), "diameters")
    u, v = plane_basis(n) if basis is None else basis
    r = 0.5 * d[:, None]
    R = camera.exterior.rotation
    c = camera.interior.c
    cols = np.stack([r * u, r * v, p - camera.exterior.centre], axis=2)  # (K, 3, 3)
    H = np.diag([c, c, 1.0]) @ (R @ cols)
    det = np.linalg.det(H)
    scale = np.abs(H).reshape(k, -1).max(axis=1) ** 3
    if np.any(np.abs(det) <= 1e-12 * scale):
        raise DegenerateGeometry("a disc is seen edge-on or passes through the camera centre")
    Hinv = np.linalg.inv(H)
    C = np.swapaxes(Hinv, 1, 2) @ np.diag([1.0, 1.0, -1.0]) @ Hinv
    C /= np.linalg.norm(C.reshape(k, -1), axis=1)[:, None, None]
    A = C[:, :2, :2]
    centre = -np.linalg.solve(A, C[:, :2, 2:3])[..., 0]
    proj = H[:, :2, 2] / H[:, 2:3, 2]
    return DiscConics(H, C, centre, proj)


def ellipse_centre_px(camera: Camera, conics: DiscConics) -> FloatArray:
    """``(K, 2)`` pixel position of each ellipse centre (distortion applied as in projection)."""
    ideal = conics.centre
    dist = camera.interior.distortion
    if dist is not None and not dist.is_zero:
        ideal = dist.distort(ideal)
    observed = ideal + np.array([camera.interior.xp, camera.interior.yp])
    if camera.pixel is None:
        raise DegenerateGeometry("the camera has no pixel geometry")
    return camera.pixel.to_pixel(observed)


def tilt_bias_mm(c: float, diameter: float, distance: float, tilt: float) -> float:
    """Exact on-axis centre shift ``−c·r²·sinθ·cosθ / (d² − r²·sin²θ)`` (mm), tilt θ in radians."""
    r = 0.5 * diameter
    return float(-c * r * r * np.sin(tilt) * np.cos(tilt) / (distance**2 - (r * np.sin(tilt)) ** 2))
