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
   then agree with EXACT to about 0.005 px; at 2 to about 0.015 px).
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
the camera simulator (three 512 × 512 frames of 8 targets take a few milliseconds).
Everything is deterministic given the ``numpy.random.Generator`` passed in.

The data types live in :mod:`spg.imaging.render_types`, the rasterising in
:mod:`spg.imaging.raster` and light and sensor in :mod:`spg.imaging.photometry`; this module
puts them together.  Conventions: object space in mm, pixels ``(column, row)`` with the
centre of the top-left pixel at ``(0, 0)``; grey levels ("DN") and electrons as stated per
field.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from spg.errors import InputError
from spg.geometry.camera import Camera
from spg.imaging.distractors import Distractor
from spg.imaging.photometry import background_electrons, bloom, digitise, noisy
from spg.imaging.raster import Layout, clip_box, layout_targets, target_patches
from spg.imaging.render_types import (
    Discs,
    Lighting,
    Optics,
    Rendering,
    RenderQuality,
    RenderSettings,
    RenderTruth,
    Sensor,
)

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


def _truth(discs: Discs, layout: Layout) -> RenderTruth:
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
    return layout_targets(camera, discs, settings or RenderSettings()).boxes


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
    layout = layout_targets(camera, discs, settings)
    expected = background_electrons(camera, settings, distractors).astype(np.float64)
    shape = expected.shape
    idx, patches = target_patches(camera, layout, settings)
    boxes = layout.boxes
    for i, patch in zip(idx.tolist(), patches, strict=True):
        ys, xs, ps, qs = clip_box(boxes[i].tolist(), shape)
        expected[ys, xs] += patch[ps, qs]
    sensor = settings.sensor
    e = noisy(expected, sensor, rng) if settings.noise and rng is not None else expected.copy()
    if sensor.blooming:
        bloom(e, sensor.full_well_e)
    expected_dn = None
    if keep_expected:
        ideal = expected.copy()
        if sensor.blooming:
            bloom(ideal, sensor.full_well_e)
        expected_dn = (ideal / sensor.e_per_dn + sensor.black_level_dn).astype(np.float32)
    return Rendering(digitise(e, sensor), _truth(discs, layout), expected_dn)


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
                e = noisy(expected, sensor, rng)
            else:
                e = expected.copy()
            if sensor.blooming:
                bloom(e, sensor.full_well_e)
            self._bank_e.append(e.astype(np.float32))
            self._bank_dn.append(digitise(e, sensor))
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
        layout = layout_targets(self.camera, discs, settings)
        idx, patches = target_patches(self.camera, layout, settings)
        if idx.size == 0:
            return Rendering(out, _truth(discs, layout))
        # Sum the targets' expected electrons first, so that overlapping boxes add up; the
        # scratch canvas is zero outside the boxes between frames.
        boxes = layout.boxes
        clipped = [clip_box(boxes[i].tolist(), self.shape) for i in idx.tolist()]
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
                bloom(e, sensor.full_well_e)
            out[ys, xs] = digitise(e, sensor)
        for ys, xs, _, _ in clipped:
            canvas[ys, xs] = 0.0
        return Rendering(out, _truth(discs, layout))
