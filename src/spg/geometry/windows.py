"""The monitoring windows (§8.5, Fig. 8.5): how big they are and which ones can be trusted.

Window size (Fig. 8.5)
----------------------
A window must hold a reference target's whole image while the target stays within the movement
tolerance of its expected position, and be as small as possible (a bigger window costs time and
lets neighbours in).  The thesis works it out for a target facing the camera: an 8 mm target at
3 m through a 13 mm lens covers 35 µm of the chip; a 2 mm movement moves it by 9 µm; the window
is therefore movement + target + movement, and "due to flooding … a slightly larger window size
will be chosen".

Here the same figures come from the calibrated camera itself.  ``J`` is the derivative of the
target's pixel position (column, row) with respect to its position in the beam frame, at its
expected position (numerically, through the camera's full model, lens distortion included).
Each row of ``J`` is perpendicular to the line of sight (moving along the ray does not move the
image), so a displacement of length ``d`` in any direction moves the image by at most
``d·‖J_col‖`` columns and ``d·‖J_row‖`` rows, and a disc of diameter ``D`` facing the camera
spans ``± D/2·‖J_col‖`` columns.  For a target on the optical axis ``‖J_col‖ = c/(distance·sh)``,
exactly Fig. 8.5.  The half window, in whole pixels, is::

    half = ceil(D/2·‖J‖ + flooding_px + tolerance·‖J‖) + margin_px        (per axis)

``flooding_px`` is how far the thresholded image of a target reaches beyond its geometric rim
(lens blur and blooming); ``margin_px`` keeps a target moved by exactly the tolerance clear of
the window's border.

Why the border matters: when a target leaves its window partly, the centroid of what is left
lags behind the target and under-states the movement.  The loop therefore also holds the beam
when any weight lies on a window's border row or column (:attr:`CentringStatus.AT_EDGE`): with
the half size above that happens only after a movement of more than the tolerance, and a window
too small for a flooded target shows up as a hold on the very first frame, never as a missed
movement.

Which windows are trusted
-------------------------
A ray (one camera's view of one target) is used only when the camera saw the target at the end
of positioning, the window lies wholly inside the image, and no other known target (another
reference target, or a chair target) can come within the window when either moves by the
tolerance: a neighbour inside the window would pull the centroid.  A target needs at least two
trusted rays to be intersected; targets with fewer are left out of monitoring and reported.

Centring every window on every frame: :mod:`spg.imaging.window_centring`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from spg.errors import InputError, ShapeError
from spg.geometry.camera import ProjectiveCamera
from spg.geometry.pixel import PixelGeometry
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "RayWindow",
    "WindowLayout",
    "WindowSettings",
    "observation_jacobian",
    "plan_windows",
]

# Central-difference step for the camera Jacobians, mm (the projection is smooth on this scale;
# the truncation error is O(step²/distance²), far below a micrometre).
_JACOBIAN_STEP_MM = 0.5


@dataclass(frozen=True)
class WindowSettings:
    """How the monitoring windows are sized (Fig. 8.5).

    Parameters
    ----------
    flooding_px : float
        How far a target's thresholded image reaches beyond its geometric rim, pixels per side
        (blur and blooming, §8.5 "flooding").
    margin_px : int
        Whole pixels added on every side beyond target + tolerance + flooding.
    min_rays : int
        Trusted rays a target needs to be monitored (2: an intersection).
    max_half_px : int
        Largest half window accepted; a bigger one means a wrong camera or target size.
    """

    flooding_px: float = 0.5
    margin_px: int = 1
    min_rays: int = 2
    max_half_px: int = 64

    def __post_init__(self) -> None:
        if not (math.isfinite(self.flooding_px) and self.flooding_px >= 0):
            raise InputError(f"must be ≥ 0, got {self.flooding_px}", field="flooding_px")
        if int(self.margin_px) != self.margin_px or self.margin_px < 0:
            raise InputError(f"must be a whole number ≥ 0, got {self.margin_px}", field="margin_px")
        if int(self.min_rays) != self.min_rays or self.min_rays < 2:
            raise InputError(f"must be an integer ≥ 2, got {self.min_rays}", field="min_rays")
        if int(self.max_half_px) != self.max_half_px or self.max_half_px < 1:
            raise InputError(f"must be an integer ≥ 1, got {self.max_half_px}", field="max_half_px")


@dataclass(frozen=True)
class RayWindow:
    """One camera's window on one reference target.

    Attributes
    ----------
    camera : int
        Index of the camera (rig order).
    target : int
        Index of the target (processing order).
    predicted_px : (2,) ndarray
        Expected image position ``(column, row)``, pixels.
    predicted_mm : (2,) ndarray
        The same in observed image mm (Eq. 2.52-2.53).
    target_half_px : (2,) ndarray
        Geometric half size of the target's image (columns, rows), Fig. 8.5.
    movement_px : (2,) ndarray
        Largest image shift for a movement of the tolerance (columns, rows).
    half_px : (2,) ndarray of int
        Half window ``(half_width, half_height)``: the window spans ``2·half + 1`` pixels.
    usable : bool
        Whether the ray is trusted (see the module notes).
    reason : str or None
        Why not, when it is not.
    """

    camera: int
    target: int
    predicted_px: FloatArray
    predicted_mm: FloatArray
    target_half_px: FloatArray
    movement_px: FloatArray
    half_px: NDArray[np.int64]
    usable: bool
    reason: str | None = None


def _pixel_of(camera: ProjectiveCamera, name: str) -> PixelGeometry:
    pixel = getattr(camera, "pixel", None)
    if not isinstance(pixel, PixelGeometry):
        raise InputError(f"camera {name} has no pixel geometry (raster)", field="cameras")
    return pixel


def observation_jacobian(
    camera: ProjectiveCamera, point_mm: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Observed image position of ``point_mm`` and its derivative with respect to the point.

    Parameters
    ----------
    camera : ProjectiveCamera
        A calibrated camera (its ``project`` applies the lens distortion).
    point_mm : (3,) ndarray
        Object point, mm (beam frame).

    Returns
    -------
    xy : (2,) ndarray
        Observed image mm (Eq. 2.50-2.51 with distortion).
    J : (2, 3) ndarray
        ``∂(x, y)/∂(X, Y, Z)``, image mm per mm, by central differences.
    """
    p = as_array(point_mm, (3,), "point_mm")
    h = _JACOBIAN_STEP_MM
    stencil = np.vstack([p, p + h * np.eye(3), p - h * np.eye(3)])
    xy = np.asarray(camera.project(stencil), dtype=np.float64)
    if not np.all(np.isfinite(xy)):
        raise InputError("the point projects to infinity in this camera", field="point_mm")
    J = (xy[1:4] - xy[4:7]).T / (2.0 * h)
    return xy[0].copy(), J


@dataclass(frozen=True)
class WindowLayout:
    """Every ray's window and which targets are monitored.

    Attributes
    ----------
    rays : tuple of RayWindow
        Camera-major: all of camera 0's windows, then camera 1's, …
    image_shapes : tuple of (int, int)
        ``(rows, columns)`` of each camera's image.
    pixel_scales : tuple of (float, float)
        ``(sh, sv)`` of each camera, mm per pixel (Eq. 2.52-2.53).
    monitored : tuple of int
        Targets with at least ``min_rays`` trusted rays, in processing order.
    excluded : tuple of (int, str)
        Targets left out of monitoring and why.
    """

    rays: tuple[RayWindow, ...]
    image_shapes: tuple[tuple[int, int], ...]
    pixel_scales: tuple[tuple[float, float], ...]
    monitored: tuple[int, ...]
    excluded: tuple[tuple[int, str], ...]

    def usable_rays(self) -> tuple[RayWindow, ...]:
        """The trusted rays of the monitored targets, camera-major."""
        keep = set(self.monitored)
        return tuple(r for r in self.rays if r.usable and r.target in keep)

    def rays_of(self, target: int) -> tuple[RayWindow, ...]:
        """The trusted rays of one target."""
        return tuple(r for r in self.usable_rays() if r.target == target)


def plan_windows(
    cameras: Sequence[ProjectiveCamera],
    camera_names: Sequence[str],
    points_mm: FloatArray,
    diameters_mm: FloatArray,
    tolerance_mm: float,
    *,
    seen: NDArray[np.bool_] | None = None,
    target_names: Sequence[str] | None = None,
    neighbours_mm: FloatArray | None = None,
    neighbour_diameters_mm: FloatArray | None = None,
    settings: WindowSettings | None = None,
) -> WindowLayout:
    """Size every monitoring window and decide which rays are trusted (Fig. 8.5, §8.5).

    Parameters
    ----------
    cameras : sequence of ProjectiveCamera
        C calibrated cameras with a pixel raster (``.pixel``), rig order.
    camera_names : sequence of str
        Their names, for messages.
    points_mm : (K, 3) ndarray
        Expected target positions (end of positioning), beam mm.
    diameters_mm : (K,) ndarray
        Target diameters, mm.
    tolerance_mm : float
        Movement tolerance, mm.
    seen : (C, K) bool ndarray, optional
        Which camera saw which target at the end of positioning (default: all).
    target_names : sequence of str, optional
        For messages (default the indices).
    neighbours_mm : (M, 3) ndarray, optional
        Other bright targets that may be in view (chair targets), beam mm.
    neighbour_diameters_mm : (M,) ndarray, optional
        Their diameters (default 8 mm).
    settings : WindowSettings, optional

    Returns
    -------
    WindowLayout

    Raises
    ------
    InputError
        A camera without a raster, a point that does not project, a window larger than
        ``max_half_px`` (wrong camera or target size).
    """
    cfg = settings if settings is not None else WindowSettings()
    C = len(cameras)
    if len(camera_names) != C:
        raise InputError(f"{len(camera_names)} names for {C} cameras", field="camera_names")
    X = as_array(points_mm, (None, 3), "points_mm")
    K = X.shape[0]
    D = as_array(diameters_mm, (K,), "diameters_mm")
    if np.any(D <= 0):
        raise InputError("target diameters must be positive", field="diameters_mm")
    if not (math.isfinite(tolerance_mm) and tolerance_mm > 0):
        raise InputError(f"must be positive, got {tolerance_mm}", field="tolerance_mm")
    names = [str(k) for k in range(K)] if target_names is None else [str(n) for n in target_names]
    seen_mask = np.ones((C, K), dtype=bool) if seen is None else np.asarray(seen, dtype=bool)
    if seen_mask.shape != (C, K):
        raise ShapeError(f"seen must have shape ({C}, {K}), got {seen_mask.shape}")
    N = (
        np.zeros((0, 3))
        if neighbours_mm is None
        else as_array(neighbours_mm, (None, 3), "neighbours_mm")
    )
    ND = (
        np.full(N.shape[0], 8.0)
        if neighbour_diameters_mm is None
        else as_array(neighbour_diameters_mm, (N.shape[0],), "neighbour_diameters_mm")
    )

    rays: list[RayWindow] = []
    shapes: list[tuple[int, int]] = []
    scales: list[tuple[float, float]] = []
    for c, cam in enumerate(cameras):
        pixel = _pixel_of(cam, camera_names[c])
        shapes.append((pixel.height, pixel.width))
        scales.append((pixel.sh, pixel.sv))
        to_px = np.array([1.0 / pixel.sh, 1.0 / pixel.sv])
        # Every reference target and neighbour this camera sees: predicted pixel and how far its
        # thresholded image may reach when it moves by the tolerance.
        labels: list[str] = []
        centres_px: list[FloatArray] = []
        reach_px: list[FloatArray] = []
        per_target: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray]] = []
        for k in range(K):
            xy, J = observation_jacobian(cam, X[k])
            gain = np.linalg.norm(J, axis=1) * to_px  # pixels per mm, (columns, rows)
            px = pixel.to_pixel(xy[None])[0]
            per_target.append((xy, px, 0.5 * D[k] * gain, tolerance_mm * gain))
            if seen_mask[c, k]:
                labels.append(names[k])
                centres_px.append(px)
                reach_px.append(0.5 * D[k] * gain + cfg.flooding_px + tolerance_mm * gain)
        for m in range(N.shape[0]):
            xy, J = observation_jacobian(cam, N[m])
            gain = np.linalg.norm(J, axis=1) * to_px
            labels.append(f"neighbour {m}")
            centres_px.append(pixel.to_pixel(xy[None])[0])
            reach_px.append(0.5 * ND[m] * gain + cfg.flooding_px + tolerance_mm * gain)
        others = np.array(centres_px).reshape(-1, 2)
        others_reach = np.array(reach_px).reshape(-1, 2)
        for k in range(K):
            xy, px, target_half, movement = per_target[k]
            half = np.ceil(target_half + cfg.flooding_px + movement).astype(np.int64)
            half += int(cfg.margin_px)
            if int(half.max()) > cfg.max_half_px:
                raise InputError(
                    f"the window of target {names[k]} in camera {camera_names[c]} would be "
                    f"{2 * int(half[0]) + 1} × {2 * int(half[1]) + 1} pixels (limit "
                    f"{2 * cfg.max_half_px + 1}): check the target size and the camera",
                    field="diameters_mm",
                )
            reason = _ray_problem(
                px, half, bool(seen_mask[c, k]), pixel, others, others_reach, labels, names[k]
            )
            rays.append(
                RayWindow(
                    camera=c,
                    target=k,
                    predicted_px=px,
                    predicted_mm=xy,
                    target_half_px=target_half,
                    movement_px=movement,
                    half_px=half,
                    usable=reason is None,
                    reason=reason,
                )
            )
    monitored: list[int] = []
    excluded: list[tuple[int, str]] = []
    for k in range(K):
        good = [r for r in rays if r.target == k and r.usable]
        if len(good) >= cfg.min_rays:
            monitored.append(k)
            continue
        why = "; ".join(
            f"{camera_names[r.camera]}: {r.reason}" for r in rays if r.target == k and not r.usable
        )
        excluded.append((k, f"{len(good)} trusted ray(s), {cfg.min_rays} needed ({why})"))
    return WindowLayout(
        tuple(rays), tuple(shapes), tuple(scales), tuple(monitored), tuple(excluded)
    )


def _ray_problem(
    px: FloatArray,
    half: NDArray[np.int64],
    seen: bool,
    pixel: PixelGeometry,
    others: FloatArray,
    others_reach: FloatArray,
    labels: Sequence[str],
    own: str,
) -> str | None:
    """Why one ray cannot be trusted, or None."""
    if not seen:
        return "not seen at the end of positioning"
    if not np.all(np.isfinite(px)):
        return "does not project into the image"
    centre = np.rint(px).astype(np.int64)
    lo = centre - half
    hi = centre + half
    if lo[0] < 0 or lo[1] < 0 or hi[0] >= pixel.width or hi[1] >= pixel.height:
        return "window reaches past the image edge"
    for j in range(others.shape[0]):
        if labels[j] == own:
            continue
        if np.all(np.abs(others[j] - centre) <= half + others_reach[j]):
            return f"{labels[j]} comes within the window"
    return None
