"""A physically based renderer of retro-reflective targets, for testing every later stage.

What a frame is made of
-----------------------
1. **Geometry** through the calibration's own camera model (:class:`spg.geometry.camera.Camera`):
   each target is a disc of given diameter and normal; its image is the perspective ellipse of
   :mod:`spg.imaging.conic`, bent by the camera's lens distortion exactly as
   ``Camera.project`` bends points, so a rendered control frame calibrates back to the camera
   that rendered it.
2. **Pixel-area integration** by supersampling, with the blur applied to the sub-samples.
   EXACT quality casts every sub-sample back through the full inverse model (pixel → image
   mm → ``Camera.undistort`` → the disc's plane), ``supersample²`` per pixel, each
   anti-aliased by its distance to the rim.  FAST quality does the same with the distortion
   linearised at each target and all targets in one batch (use ``supersample`` ≥ 4: centres
   then agree with EXACT to about 0.003 px).
3. **Brightness**: a retro-reflector lit from the camera returns light ∝ 1/d² (d: distance),
   times ``cos(entrance angle)^retro_exponent``; the lens' illumination fall-off multiplies
   everything by ``cos(field angle)^falloff_exponent`` (cos⁴ law by default).
4. **Lens blur**: a Gaussian PSF, applied to the sub-samples and integrated over each pixel.
5. **Sensor**: photon (Poisson) noise on the electrons, Gaussian read noise, charge beyond the
   full well spilling up and down the column (blooming — the thesis' "flooding", §8.5), then
   conversion to grey levels with a black level, 8-bit quantisation and clipping at 255.

Two entry points: :func:`render` draws one frame completely (noise on every pixel);
:class:`FrameRenderer` prepares a camera's background once — with a small bank of noisy
background frames — and then renders each frame only inside the targets' bounding boxes, for
the camera simulator (three 512 × 512 frames take well under a few milliseconds).
Everything is deterministic given the ``numpy.random.Generator`` passed in.

Conventions: object space in mm, pixels ``(column, row)`` with the centre of the top-left pixel
at ``(0, 0)``; grey levels ("DN") and electrons as stated per field.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from spg.errors import InputError
from spg.geometry._validate import FloatArray, as_array
from spg.geometry.camera import Camera
from spg.imaging.conic import DiscConics, disc_conics, plane_basis
from spg.imaging.distractors import Distractor, draw_distractors
from spg.imaging.refine import NoiseModel

__all__ = [
    "Discs",
    "FrameRenderer",
    "Lighting",
    "Optics",
    "RenderQuality",
    "RenderSettings",
    "RenderTruth",
    "Rendering",
    "Sensor",
    "background_electrons",
    "render",
    "target_boxes",
]

_RIM_POINTS = 24
_RIM_COS = np.cos(np.linspace(0.0, 2 * np.pi, _RIM_POINTS, endpoint=False))
_RIM_SIN = np.sin(np.linspace(0.0, 2 * np.pi, _RIM_POINTS, endpoint=False))


class RenderQuality(enum.Enum):
    """Pixel integration method (see the module notes)."""

    EXACT = "exact"
    FAST = "fast"


def _positive(value: float, name: str, *, zero: bool = False) -> float:
    ok = math.isfinite(value) and (value >= 0 if zero else value > 0)
    if not ok:
        raise InputError(f"must be {'≥ 0' if zero else 'positive'}, got {value}", field=name)
    return float(value)


@dataclass(frozen=True)
class Sensor:
    """The camera's sensor and digitiser.

    Parameters
    ----------
    e_per_dn : float
        Electrons per grey level.
    read_noise_e : float
        Read noise, electrons (1 σ).
    full_well_e : float
        Charge a pixel holds before blooming, electrons.
    black_level_dn : float
        Grey level of zero signal.
    blooming : bool
        Spill charge beyond the full well along the column.
    """

    e_per_dn: float = 40.0
    read_noise_e: float = 20.0
    full_well_e: float = 10_000.0
    black_level_dn: float = 8.0
    blooming: bool = True

    def __post_init__(self) -> None:
        _positive(self.e_per_dn, "e_per_dn")
        _positive(self.read_noise_e, "read_noise_e", zero=True)
        _positive(self.full_well_e, "full_well_e")
        _positive(self.black_level_dn, "black_level_dn", zero=True)

    def noise_model(self) -> NoiseModel:
        """The matching :class:`~spg.imaging.refine.NoiseModel` (grey levels)."""
        return NoiseModel(self.e_per_dn, self.read_noise_e / self.e_per_dn, self.black_level_dn)


@dataclass(frozen=True)
class Optics:
    """Lens blur (Gaussian PSF σ, pixels) and illumination fall-off exponent (cos^k)."""

    psf_sigma_px: float = 0.6
    falloff_exponent: float = 4.0

    def __post_init__(self) -> None:
        _positive(self.psf_sigma_px, "psf_sigma_px", zero=True)
        _positive(self.falloff_exponent, "falloff_exponent", zero=True)


@dataclass(frozen=True)
class Lighting:
    """Target and background brightness.

    Parameters
    ----------
    target_level_dn : float
        Grey levels above black of a pixel wholly covered by a target that faces the camera at
        ``reference_distance_mm`` on the optical axis, before blur.
    reference_distance_mm : float
    retro_exponent : float
        Retro-reflectance falls as ``cos(entrance angle)^retro_exponent``.
    ambient_dn : float
        Uniform dark-background level, grey levels above black.
    """

    target_level_dn: float = 200.0
    reference_distance_mm: float = 3000.0
    retro_exponent: float = 1.0
    ambient_dn: float = 6.0

    def __post_init__(self) -> None:
        _positive(self.target_level_dn, "target_level_dn", zero=True)
        _positive(self.reference_distance_mm, "reference_distance_mm")
        _positive(self.retro_exponent, "retro_exponent", zero=True)
        _positive(self.ambient_dn, "ambient_dn", zero=True)


@dataclass(frozen=True)
class RenderSettings:
    """Everything about a rendering but the scene.

    Parameters
    ----------
    sensor, optics, lighting
    quality : RenderQuality
    supersample : int
        Sub-samples per pixel side (1-32).
    noise : bool
        Photon and read noise; off gives the expected image, quantised.
    """

    sensor: Sensor = field(default_factory=Sensor)
    optics: Optics = field(default_factory=Optics)
    lighting: Lighting = field(default_factory=Lighting)
    quality: RenderQuality = RenderQuality.EXACT
    supersample: int = 8
    noise: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.supersample, int) or not 1 <= self.supersample <= 32:
            raise InputError(
                f"must be an integer 1-32, got {self.supersample}", field="supersample"
            )


@dataclass(frozen=True)
class Discs:
    """K circular retro-reflective targets.

    Parameters
    ----------
    ids : tuple of str
    centres : (K, 3) float64
        Disc centres, object mm.
    normals : (K, 3) float64
        Outward normals (normalised on construction).
    diameters : (K,) float64
        mm.
    reflectance : (K,) float64, optional
        Relative retro-reflectance (default 1).
    """

    ids: tuple[str, ...]
    centres: FloatArray
    normals: FloatArray
    diameters: FloatArray
    reflectance: FloatArray | None = None

    def __post_init__(self) -> None:
        k = len(self.ids)
        if len(set(self.ids)) != k:
            raise InputError("target ids must be unique", field="ids")
        c = as_array(self.centres, (k, 3), "centres")
        n = as_array(self.normals, (k, 3), "normals")
        norm = np.linalg.norm(n, axis=1)
        if np.any(norm < 1e-12):
            raise InputError("a target normal is zero", field="normals")
        d = as_array(self.diameters, (k,), "diameters")
        if np.any(d <= 0):
            raise InputError("target diameters must be positive", field="diameters")
        refl = np.ones(k) if self.reflectance is None else as_array(self.reflectance, (k,), "r")
        if np.any(refl < 0):
            raise InputError("reflectance must be ≥ 0", field="reflectance")
        object.__setattr__(self, "ids", tuple(str(i) for i in self.ids))
        object.__setattr__(self, "centres", c)
        object.__setattr__(self, "normals", n / norm[:, None])
        object.__setattr__(self, "diameters", d)
        object.__setattr__(self, "reflectance", refl)

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def facing(
        cls, ids: Sequence[str], centres: ArrayLike, diameter: float, towards: ArrayLike
    ) -> Discs:
        """Discs of one diameter, each facing the point ``towards`` (e.g. a camera centre)."""
        c = as_array(centres, (len(ids), 3), "centres")
        t = as_array(towards, (3,), "towards")
        return cls(tuple(ids), c, t - c, np.full(len(ids), float(diameter)))

    def moved(self, centres: ArrayLike, normals: ArrayLike | None = None) -> Discs:
        """The same targets at new positions (and orientations), e.g. a moving patient."""
        return Discs(
            self.ids,
            np.asarray(centres, dtype=np.float64),
            self.normals if normals is None else np.asarray(normals, dtype=np.float64),
            self.diameters,
            self.reflectance,
        )


@dataclass(frozen=True)
class RenderTruth:
    """What was rendered, for checking detections.

    Attributes
    ----------
    ids : tuple of str
    projected_px : (K, 2)
        ``Camera.project_pixel`` of each disc centre.
    ellipse_px : (K, 2)
        Centre of each disc's image (the perspective ellipse), pixels — what an unbiased
        centring should find; differs from ``projected_px`` by the tiny perspective bias.
    visible : (K,) bool
        In front of the camera, facing it and (at least partly) inside the image.
    boxes : (K, 4) int64
        The pixel block rendered for each target ``(left, top, width, height)`` (zeros where
        not visible), including the blur margin; may reach past the image edge.
    level_e : (K,) float64
        Electrons of a wholly covered pixel of each target after every fall-off, before blur.
    """

    ids: tuple[str, ...]
    projected_px: FloatArray
    ellipse_px: FloatArray
    visible: NDArray[np.bool_]
    boxes: NDArray[np.int64]
    level_e: FloatArray


@dataclass(frozen=True)
class Rendering:
    """A rendered frame and its truth.

    Attributes
    ----------
    image : (H, W) uint8
    truth : RenderTruth
    expected_dn : (H, W) float32 or None
        The noise-free image in grey levels before quantisation (when asked for).
    """

    image: NDArray[np.uint8]
    truth: RenderTruth
    expected_dn: NDArray[np.float32] | None = None


# ---------------------------------------------------------------------------------------------
# Geometry and brightness of the targets


@dataclass(frozen=True)
class _Layout:
    conics: DiscConics
    visible: NDArray[np.bool_]
    discs: NDArray[np.int64]  # (K, 4) pixel block holding each disc's outline (+1 px)
    margin: int  # blur margin round each disc block
    level_e: FloatArray
    projected_px: FloatArray
    ellipse_px: FloatArray
    # (K, 3, 3): local affine map, pixel offset from the ellipse centre → ideal reduced mm
    local: FloatArray

    @property
    def boxes(self) -> NDArray[np.int64]:
        """Rendered blocks: the disc blocks grown by the blur margin (zeros where not visible)."""
        m = self.margin
        out = self.discs + np.array([-m, -m, 2 * m, 2 * m])
        out[~self.visible] = 0
        return out


def _layout(camera: Camera, discs: Discs, settings: RenderSettings) -> _Layout:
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
        ideal0, jac = _local_affine(camera, projected[idx])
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
    return _Layout(conics, usable, disc_boxes, margin, level, projected, ellipse, local)


def _local_affine(camera: Camera, centres_px: FloatArray) -> tuple[FloatArray, FloatArray]:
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
    ideal = _pixel_to_ideal(camera, probes).reshape(5, k, 2)
    jac = np.empty((k, 2, 2))
    jac[:, :, 0] = (ideal[1] - ideal[2]) / (2 * step)
    jac[:, :, 1] = (ideal[3] - ideal[4]) / (2 * step)
    return ideal[0], jac


def _pixel_to_ideal(camera: Camera, pixel: FloatArray) -> FloatArray:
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
    ideal = _pixel_to_ideal(camera, grid.reshape(-1, 2))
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


def _target_patches(
    camera: Camera, layout: _Layout, settings: RenderSettings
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


def _clip_box(box: Sequence[int], shape: tuple[int, int]) -> tuple[slice, slice, slice, slice]:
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


# ---------------------------------------------------------------------------------------------
# Background, sensor


def _falloff_map(camera: Camera, shape: tuple[int, int], exponent: float) -> NDArray[np.float32]:
    """``cos(field angle)^exponent`` per pixel, from a coarse grid (it varies slowly)."""
    h, w = shape
    step = 8
    rows = np.append(np.arange(0, h, step), h - 1).astype(np.float64)
    cols = np.append(np.arange(0, w, step), w - 1).astype(np.float64)
    grid = np.stack(np.meshgrid(cols, rows), axis=-1).reshape(-1, 2)
    ideal = _pixel_to_ideal(camera, grid)
    c = camera.interior.c
    cos_f = abs(c) / np.sqrt(ideal[:, 0] ** 2 + ideal[:, 1] ** 2 + c * c)
    coarse = (cos_f**exponent).reshape(rows.size, cols.size)
    # Bilinear interpolation onto every pixel.
    fr = np.interp(np.arange(h), rows, np.arange(rows.size))
    fc = np.interp(np.arange(w), cols, np.arange(cols.size))
    r0 = np.minimum(fr.astype(int), rows.size - 2)
    c0 = np.minimum(fc.astype(int), cols.size - 2)
    tr, tc = (fr - r0)[:, None], (fc - c0)[None, :]
    out = (
        coarse[r0][:, c0] * (1 - tr) * (1 - tc)
        + coarse[r0 + 1][:, c0] * tr * (1 - tc)
        + coarse[r0][:, c0 + 1] * (1 - tr) * tc
        + coarse[r0 + 1][:, c0 + 1] * tr * tc
    )
    return out.astype(np.float32)


def background_electrons(
    camera: Camera, settings: RenderSettings, distractors: Sequence[Distractor] = ()
) -> NDArray[np.float32]:
    """Expected background electrons ``(H, W)``: ambient, distractors, fall-off, no targets."""
    if camera.pixel is None:
        raise InputError("the camera needs its pixel geometry to render", field="pixel")
    shape = (camera.pixel.height, camera.pixel.width)
    grey = draw_distractors(shape, distractors, settings.lighting.ambient_dn)
    fall = _falloff_map(camera, shape, settings.optics.falloff_exponent)
    return grey * fall * np.float32(settings.sensor.e_per_dn)


def _bloom(e: FloatArray, full_well: float) -> None:
    """Spill charge beyond the full well along each column, in place (CCD blooming).

    Each over-full run of pixels keeps a full well per pixel; its excess goes half up and half
    down the column, filling the neighbours in turn to the full well.  Charge pushed past the
    first or last row is lost.  Only columns with an over-full pixel are visited.
    """
    if e.max(initial=0.0) <= full_well:
        return
    for c in np.flatnonzero((e > full_well).any(axis=0)).tolist():
        col = e[:, c].copy()
        for _ in range(col.size):  # each pass settles one over-full run
            over = np.flatnonzero(col > full_well)
            if over.size == 0:
                break
            i = j = int(over[0])
            while j + 1 < col.size and col[j + 1] > full_well:
                j += 1
            excess = float(np.sum(col[i : j + 1] - full_well))
            col[i : j + 1] = full_well
            _spill(col[:i][::-1], 0.5 * excess, full_well)
            _spill(col[j + 1 :], 0.5 * excess, full_well)
        e[:, c] = col


def _spill(cells: FloatArray, amount: float, full_well: float) -> None:
    """Fill ``cells`` (a view, nearest first) to the full well with ``amount`` of charge."""
    if cells.size == 0 or amount <= 0:
        return
    room = np.maximum(full_well - cells, 0.0)
    filled = np.cumsum(room)
    n = int(np.searchsorted(filled, amount))  # cells [0, n) fill up completely
    cells[:n] += room[:n]
    if n < cells.size:
        cells[n] += amount - (filled[n - 1] if n else 0.0)


def _digitise(e: FloatArray, sensor: Sensor) -> NDArray[np.uint8]:
    dn = e / sensor.e_per_dn + sensor.black_level_dn
    return np.clip(np.rint(dn), 0, 255).astype(np.uint8)


def _noisy(expected: FloatArray, sensor: Sensor, rng: np.random.Generator) -> FloatArray:
    e = rng.poisson(np.maximum(expected, 0.0)).astype(np.float64)
    if sensor.read_noise_e > 0:
        e += rng.normal(0.0, sensor.read_noise_e, e.shape)
    return e


def _truth(discs: Discs, layout: _Layout) -> RenderTruth:
    return RenderTruth(
        ids=discs.ids,
        projected_px=layout.projected_px,
        ellipse_px=layout.ellipse_px,
        visible=layout.visible,
        boxes=layout.boxes,
        level_e=layout.level_e,
    )


def target_boxes(
    camera: Camera, discs: Discs, settings: RenderSettings | None = None
) -> NDArray[np.int64]:
    """``(K, 4)`` pixel blocks ``(left, top, width, height)`` the targets are rendered in.

    Zeros for targets that would not be visible; use it e.g. to keep distractors clear of them.
    """
    return _layout(camera, discs, settings or RenderSettings()).boxes


def render(
    camera: Camera,
    discs: Discs,
    settings: RenderSettings | None = None,
    distractors: Sequence[Distractor] = (),
    rng: np.random.Generator | None = None,
    *,
    keep_expected: bool = False,
) -> Rendering:
    """Render one complete frame of ``discs`` seen by ``camera`` (see the module notes).

    Parameters
    ----------
    camera : Camera
        With pixel geometry; the same model calibration estimates.
    discs : Discs
    settings : RenderSettings, optional
    distractors : sequence of Distractor
    rng : numpy.random.Generator, optional
        The noise source; required when ``settings.noise`` is on.
    keep_expected : bool
        Also return the noise-free image in grey levels (before quantisation).
    """
    settings = settings or RenderSettings()
    if settings.noise and rng is None:
        raise InputError("a random generator is needed for a noisy rendering", field="rng")
    layout = _layout(camera, discs, settings)
    expected = background_electrons(camera, settings, distractors).astype(np.float64)
    shape = expected.shape
    idx, patches = _target_patches(camera, layout, settings)
    boxes = layout.boxes
    for i, patch in zip(idx.tolist(), patches, strict=True):
        ys, xs, ps, qs = _clip_box(boxes[i].tolist(), shape)
        expected[ys, xs] += patch[ps, qs]
    sensor = settings.sensor
    e = _noisy(expected, sensor, rng) if settings.noise and rng is not None else expected.copy()
    if sensor.blooming:
        _bloom(e, sensor.full_well_e)
    expected_dn = None
    if keep_expected:
        ideal = expected.copy()
        if sensor.blooming:
            _bloom(ideal, sensor.full_well_e)
        expected_dn = (ideal / sensor.e_per_dn + sensor.black_level_dn).astype(np.float32)
    return Rendering(_digitise(e, sensor), _truth(discs, layout), expected_dn)


class FrameRenderer:
    """The simulator's fast path: a camera's background prepared once, targets per frame.

    Not safe to share between threads (it keeps a scratch canvas).

    The background (ambient light, distractors, fall-off) and a bank of ``bank_size``
    independently noisy versions of it are computed on construction.  Each frame picks one bank
    frame and renders only inside the targets' boxes: the target's own photon noise is drawn
    there (the sum of independent Poisson counts is Poisson), then blooming and quantisation
    are applied to the box.  Blooming therefore stays inside each target's box, and the
    background noise repeats with period ``bank_size`` — both acceptable for a simulator, which
    is what this class is for; :func:`render` has neither shortcut.

    Parameters
    ----------
    camera : Camera
    settings : RenderSettings, optional
        ``quality`` FAST is the usual choice here.
    distractors : sequence of Distractor
    rng : numpy.random.Generator
        Draws the background bank.
    bank_size : int
    """

    def __init__(
        self,
        camera: Camera,
        settings: RenderSettings | None = None,
        distractors: Sequence[Distractor] = (),
        rng: np.random.Generator | None = None,
        *,
        bank_size: int = 4,
    ) -> None:
        self.camera = camera
        self.settings = settings or RenderSettings(quality=RenderQuality.FAST, supersample=2)
        if self.settings.noise and rng is None:
            raise InputError("a random generator is needed for noisy frames", field="rng")
        if not isinstance(bank_size, int) or bank_size < 1:
            raise InputError(f"must be a positive integer, got {bank_size}", field="bank_size")
        expected = background_electrons(camera, self.settings, distractors).astype(np.float64)
        sensor = self.settings.sensor
        count = bank_size if self.settings.noise else 1
        self._bank_e: list[NDArray[np.float32]] = []
        self._bank_dn: list[NDArray[np.uint8]] = []
        for _ in range(count):
            if self.settings.noise and rng is not None:
                e = _noisy(expected, sensor, rng)
            else:
                e = expected.copy()
            if sensor.blooming:
                _bloom(e, sensor.full_well_e)
            self._bank_e.append(e.astype(np.float32))
            self._bank_dn.append(_digitise(e, sensor))
        self.shape = expected.shape
        self._canvas = np.zeros(self.shape, dtype=np.float64)

    def render(self, discs: Discs, rng: np.random.Generator | None = None) -> Rendering:
        """One frame of ``discs`` (uint8) with its truth; ``rng`` is needed when noisy."""
        settings = self.settings
        if settings.noise and rng is None:
            raise InputError("a random generator is needed for a noisy frame", field="rng")
        pick = int(rng.integers(len(self._bank_dn))) if rng is not None else 0
        out = self._bank_dn[pick].copy()
        bank_e = self._bank_e[pick]
        layout = _layout(self.camera, discs, settings)
        idx, patches = _target_patches(self.camera, layout, settings)
        if idx.size == 0:
            return Rendering(out, _truth(discs, layout))
        # Sum the targets' expected electrons first, so that overlapping boxes add up; the
        # scratch canvas is zero outside the boxes between frames.
        boxes = layout.boxes
        clipped = [_clip_box(boxes[i].tolist(), self.shape) for i in idx.tolist()]
        canvas = self._canvas
        for (ys, xs, ps, qs), patch in zip(clipped, patches, strict=True):
            canvas[ys, xs] += patch[ps, qs]
        sensor = settings.sensor
        for ys, xs, _, _ in clipped:
            sig = canvas[ys, xs]
            if sig.size == 0:
                continue
            if settings.noise and rng is not None:
                sig = rng.poisson(np.maximum(sig, 0.0)).astype(np.float64)
            e = bank_e[ys, xs] + sig
            if sensor.blooming:
                _bloom(e, sensor.full_well_e)
            out[ys, xs] = _digitise(e, sensor)
        for ys, xs, _, _ in clipped:
            canvas[ys, xs] = 0.0
        return Rendering(out, _truth(discs, layout))
