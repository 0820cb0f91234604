"""Rasterising targets: where each disc falls, how much of each pixel it covers, its blur.

The geometry half of :mod:`spg.imaging.synth`: the targets' layout through the camera model
(visibility, blocks, brightness), sub-sample coverage cast back through the inverse model
(exactly, or with the distortion linearised per target) and the PSF applied to the sub-samples.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

from spg.errors import InputError
from spg.geometry.camera import Camera
from spg.geometry.validate import FloatArray
from spg.imaging.conic import DiscConics, disc_conics, plane_basis
from spg.imaging.render_types import Discs, RenderQuality, RenderSettings

_RIM_POINTS = 24
_RIM_COS = np.cos(np.linspace(0.0, 2 * np.pi, _RIM_POINTS, endpoint=False))
_RIM_SIN = np.sin(np.linspace(0.0, 2 * np.pi, _RIM_POINTS, endpoint=False))


@dataclass(frozen=True)
class Layout:
    """Where K targets fall in one camera's image, and how bright they are.

    Attributes
    ----------
    conics : DiscConics
        The discs' perspective ellipses (zeros for targets not visible).
    visible : (K,) bool
        In front of the camera, facing it, and reaching into the image.
    discs : (K, 4) int64
        Pixel block ``(left, top, width, height)`` holding each disc's outline, plus one pixel.
    margin : int
        Blur margin round each disc block, pixels.
    level_e : (K,) float64
        Electrons of a wholly covered pixel, after every fall-off, before blur.
    projected_px, ellipse_px : (K, 2) float64
        ``Camera.project_pixel`` of each disc centre, and each ellipse's centre, pixels.
    local : (K, 3, 3) float64
        Local affine map: pixel offset from the ellipse centre → ideal reduced image mm.
    """

    conics: DiscConics
    visible: NDArray[np.bool_]
    discs: NDArray[np.int64]
    margin: int
    level_e: FloatArray
    projected_px: FloatArray
    ellipse_px: FloatArray
    local: FloatArray

    @property
    def boxes(self) -> NDArray[np.int64]:
        """Rendered blocks: the disc blocks grown by the blur margin (zeros where not visible)."""
        m = self.margin
        out = self.discs + np.array([-m, -m, 2 * m, 2 * m])
        out[~self.visible] = 0
        return out


def layout_targets(camera: Camera, discs: Discs, settings: RenderSettings) -> Layout:
    """Visibility, image blocks, ellipses and brightness of ``discs`` seen by ``camera``."""
    if camera.pixel is None:
        raise InputError("the camera needs its pixel geometry to render", field="pixel")
    px = camera.pixel
    k = len(discs)
    q = camera.camera_frame(discs.centres)
    to_camera = camera.exterior.centre - discs.centres
    dist = np.linalg.norm(to_camera, axis=1)
    cos_entry = np.einsum("ki,ki->k", discs.normals, to_camera) / np.maximum(dist, 1e-12)
    in_front = q[:, 2] * camera.interior.c > 0
    usable = in_front & (cos_entry > 0.05)
    disc_boxes = np.zeros((k, 4), dtype=np.int64)
    margin = math.ceil(4.0 * settings.optics.psf_sigma_px) + 1
    level = np.zeros(k)
    conics = DiscConics(
        np.zeros((k, 3, 3)), np.zeros((k, 3, 3)), np.zeros((k, 2)), np.zeros((k, 2))
    )
    local = np.zeros((k, 3, 3))
    idx = np.flatnonzero(usable)
    if idx.size == 0:
        projected = camera.project_pixel(discs.centres)
        ellipse = projected.copy()
    else:
        u, v = plane_basis(discs.normals[idx])
        sub = disc_conics(
            camera, discs.centres[idx], discs.normals[idx], discs.diameters[idx], basis=(u, v)
        )
        for name in ("homography", "conic", "centre", "projected"):
            getattr(conics, name)[idx] = getattr(sub, name)
        r = 0.5 * discs.diameters[idx][:, None, None]
        rim = discs.centres[idx][:, None, :] + r * (
            _RIM_COS[None, :, None] * u[:, None, :] + _RIM_SIN[None, :, None] * v[:, None, :]
        )
        # One projection (one inversion of the distortion) for the centres and the rims.
        both = camera.project_pixel(np.concatenate([discs.centres, rim.reshape(-1, 3)]))
        projected = both[:k]
        rim_px = both[k:].reshape(idx.size, _RIM_POINTS, 2)
        # The ellipse centre lies a tiny perspective shift (≪ 0.01 px) from the projected centre:
        # map the shift through the local affine inverse of the distortion (its error is of the
        # order of the shift squared).
        ideal0, jac = local_affine(camera, projected[idx])
        ellipse = projected.copy()
        ellipse[idx] += np.linalg.solve(jac, (sub.centre - ideal0)[:, :, None])[:, :, 0]
        local[idx, :2, :2] = jac
        local[idx, :2, 2] = sub.centre
        local[idx, 2, 2] = 1.0
        # The polygon through the rim points lies inside the ellipse by at most r·(1 − cos(π/n))
        # of its size; one extra pixel all round covers that.
        lo = np.floor(rim_px.min(axis=1)).astype(np.int64) - 1
        hi = np.ceil(rim_px.max(axis=1)).astype(np.int64) + 1
        disc_boxes[idx] = np.column_stack([lo, hi - lo + 1])
        onscreen = (
            (hi[:, 0] + margin >= 0)
            & (hi[:, 1] + margin >= 0)
            & (lo[:, 0] - margin < px.width)
            & (lo[:, 1] - margin < px.height)
        )
        usable[idx] = onscreen
        light = settings.lighting
        qn = q[idx]
        cos_field = np.abs(qn[:, 2]) / np.linalg.norm(qn, axis=1)
        level[idx] = (
            light.target_level_dn
            * settings.sensor.e_per_dn
            * discs.reflectance[idx]  # type: ignore[index]
            * (light.reference_distance_mm / dist[idx]) ** 2
            * cos_entry[idx] ** light.retro_exponent
            * cos_field**settings.optics.falloff_exponent
        )
        level[~usable] = 0.0
        disc_boxes[~usable] = 0
    return Layout(conics, usable, disc_boxes, margin, level, projected, ellipse, local)


def local_affine(camera: Camera, centres_px: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Ideal reduced mm at each pixel ``(K, 2)`` and the Jacobian ∂ideal/∂pixel ``(K, 2, 2)``."""
    k = centres_px.shape[0]
    step = 0.5
    probes = np.concatenate(
        [
            centres_px,
            centres_px + np.array([step, 0.0]),
            centres_px - np.array([step, 0.0]),
            centres_px + np.array([0.0, step]),
            centres_px - np.array([0.0, step]),
        ]
    )
    ideal = pixel_to_ideal(camera, probes).reshape(5, k, 2)
    jac = np.empty((k, 2, 2))
    jac[:, :, 0] = (ideal[1] - ideal[2]) / (2 * step)
    jac[:, :, 1] = (ideal[3] - ideal[4]) / (2 * step)
    return ideal[0], jac


def pixel_to_ideal(camera: Camera, pixel: FloatArray) -> FloatArray:
    """``(N, 2)`` pixel → ideal reduced image mm (the exact inverse of projection's last steps)."""
    assert camera.pixel is not None
    observed = camera.pixel.to_image_mm(pixel)
    return camera.undistort(observed) - np.array([camera.interior.xp, camera.interior.yp])


def _subsample_offsets(s: int) -> FloatArray:
    return (np.arange(s) + 0.5) / s - 0.5


def _coverage_exact(
    camera: Camera, homography: FloatArray, box: NDArray[np.int64], s: int
) -> FloatArray:
    """Coverage ``(h·s, w·s)`` of one box's sub-samples, each cast back through the model."""
    x0, y0, w, h = (int(v) for v in box)
    off = _subsample_offsets(s)
    cols = (x0 + np.arange(w)[:, None] + off[None, :]).reshape(-1)
    rows = (y0 + np.arange(h)[:, None] + off[None, :]).reshape(-1)
    grid = np.empty((rows.size, cols.size, 2))
    grid[..., 0] = cols[None, :]
    grid[..., 1] = rows[:, None]
    ideal = pixel_to_ideal(camera, grid.reshape(-1, 2))
    hinv = np.linalg.inv(homography)
    a = hinv[0, 0] * ideal[:, 0] + hinv[0, 1] * ideal[:, 1] + hinv[0, 2]
    b = hinv[1, 0] * ideal[:, 0] + hinv[1, 1] * ideal[:, 1] + hinv[1, 2]
    z = hinv[2, 0] * ideal[:, 0] + hinv[2, 1] * ideal[:, 1] + hinv[2, 2]
    # Radius in units of the disc's radius, and its signed distance from the rim in sub-sample
    # steps (through the local gradient): each sub-sample is anti-aliased, not just counted.
    rho = (np.sqrt(a * a + b * b) / np.abs(z)).reshape(h * s, w * s)
    g_row, g_col = np.gradient(rho)
    slope = np.maximum(np.hypot(g_row, g_col), 1e-12)
    return np.clip(0.5 - (rho - 1.0) / slope, 0.0, 1.0)


def _coverage_fast(
    homographies: FloatArray,
    local: FloatArray,
    centres_px: FloatArray,
    boxes: NDArray[np.int64],
    s: int,
) -> FloatArray:
    """Sub-sample coverage ``(K, hmax·s, wmax·s)`` of K boxes at once.

    As :func:`_coverage_exact`, but with the pixel → ideal-image map (the distortion)
    linearised at each ellipse centre (``local``: pixel offset → ideal reduced mm) — targets
    span a few pixels, so the neglected second-order term is far below a thousandth of a pixel
    — and all boxes in one batch.
    """
    k = boxes.shape[0]
    M = np.linalg.inv(homographies) @ local  # local pixel offset → unit-disc plane (homogeneous)
    hmax, wmax = int(boxes[:, 3].max()), int(boxes[:, 2].max())
    off = _subsample_offsets(s)
    dx = (boxes[:, 0:1, None] + np.arange(wmax)[None, :, None] + off).reshape(k, -1)
    dy = (boxes[:, 1:2, None] + np.arange(hmax)[None, :, None] + off).reshape(k, -1)
    X = (dx - centres_px[:, 0:1])[:, None, :]
    Y = (dy - centres_px[:, 1:2])[:, :, None]
    a = M[:, 0, 0, None, None] * X + M[:, 0, 1, None, None] * Y + M[:, 0, 2, None, None]
    b = M[:, 1, 0, None, None] * X + M[:, 1, 1, None, None] * Y + M[:, 1, 2, None, None]
    z = M[:, 2, 0, None, None] * X + M[:, 2, 1, None, None] * Y + M[:, 2, 2, None, None]
    r = np.maximum(np.sqrt(a * a + b * b), 1e-300)
    rho = r / np.abs(z)

    # Analytic gradient of ρ = |(a, b)| / |z| per pixel, then per sub-sample step (÷ s).
    def d(axis: int) -> FloatArray:
        ma = M[:, 0, axis, None, None]
        mb = M[:, 1, axis, None, None]
        mz = M[:, 2, axis, None, None]
        return (a * ma + b * mb) / (r * np.abs(z)) - rho * mz / z

    slope = np.maximum(np.hypot(d(0), d(1)) / s, 1e-12)
    return np.clip(0.5 - (rho - 1.0) / slope, 0.0, 1.0)


def _blur_matrix(n: int, s: int, margin: int, sigma: float) -> FloatArray:
    """``(n + 2·margin, n·s)``: sub-sample coverage → pixel values, through PSF and pixel area.

    The sub-samples cover ``n`` pixels, which sit ``margin`` pixels inside the output block.
    Entry ``[j, m]`` is the share of sub-sample ``m`` (at ``u_m``, one of ``s`` per pixel) that a
    Gaussian PSF puts into pixel ``j``: ``Φ((j + ½ − u_m)/σ) − Φ((j − ½ − u_m)/σ)``, divided by
    ``s`` (each sub-sample stands for ``1/s`` of a pixel along this axis).  Blurring the
    sub-samples, not the finished pixels, matters: a discrete blur of already-integrated pixels
    keeps their sampling error (the centre of gravity of a convolution with a symmetric kernel
    does not move), whereas this is the continuous convolution, sampled finely.
    """
    m = np.arange(n * s)
    u = (margin + m // s + _subsample_offsets(s)[m % s])[None, :]
    j = np.arange(n + 2 * margin)[:, None].astype(np.float64)
    if sigma <= 0:
        return (np.abs(u - j) <= 0.5).astype(np.float64) / s
    return (ndtr((j + 0.5 - u) / sigma) - ndtr((j - 0.5 - u) / sigma)) / s


def target_patches(
    camera: Camera, layout: Layout, settings: RenderSettings
) -> tuple[NDArray[np.int64], list[FloatArray]]:
    """Indices of the visible targets and their expected electron patches (``layout.boxes``)."""
    idx = np.flatnonzero(layout.visible)
    s = settings.supersample
    sigma = settings.optics.psf_sigma_px
    m = layout.margin
    patches: list[FloatArray] = []
    if idx.size == 0:
        return idx, patches
    discs = layout.discs[idx]
    if settings.quality is RenderQuality.FAST:
        cov = _coverage_fast(
            layout.conics.homography[idx], layout.local[idx], layout.ellipse_px[idx], discs, s
        )
        hmax, wmax = cov.shape[1] // s, cov.shape[2] // s
        blurred = _blur_matrix(hmax, s, m, sigma) @ cov @ _blur_matrix(wmax, s, m, sigma).T
        for j, (w, h) in enumerate(discs[:, 2:4].tolist()):
            patches.append(blurred[j, : h + 2 * m, : w + 2 * m] * layout.level_e[idx[j]])
        return idx, patches
    for j, i in enumerate(idx.tolist()):
        cov = _coverage_exact(camera, layout.conics.homography[i], discs[j], s)
        h, w = cov.shape[0] // s, cov.shape[1] // s
        blurred = _blur_matrix(h, s, m, sigma) @ cov @ _blur_matrix(w, s, m, sigma).T
        patches.append(blurred * layout.level_e[i])
    return idx, patches


def clip_box(box: Sequence[int], shape: tuple[int, int]) -> tuple[slice, slice, slice, slice]:
    """Image and patch slices of the part of ``box`` inside the image."""
    x0, y0, w, h = box
    ix0, iy0 = max(x0, 0), max(y0, 0)
    ix1, iy1 = min(x0 + w, shape[1]), min(y0 + h, shape[0])
    return (
        slice(iy0, iy1),
        slice(ix0, ix1),
        slice(iy0 - y0, iy1 - y0),
        slice(ix0 - x0, ix1 - x0),
    )
