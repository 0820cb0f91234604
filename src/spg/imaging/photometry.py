"""Light and sensor: background and fall-off, photon and read noise, blooming, digitising.

The photometric half of :mod:`spg.imaging.synth`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from spg.errors import InputError
from spg.geometry.camera import Camera
from spg.geometry.validate import FloatArray
from spg.imaging.distractors import Distractor, draw_distractors
from spg.imaging.raster import pixel_to_ideal
from spg.imaging.render_types import RenderSettings, Sensor

__all__ = ["background_electrons", "bloom", "digitise", "falloff_map", "noisy"]


def falloff_map(camera: Camera, shape: tuple[int, int], exponent: float) -> NDArray[np.float32]:
    """``cos(field angle)^exponent`` per pixel, from a coarse grid (it varies slowly)."""
    h, w = shape
    step = 8
    rows = np.append(np.arange(0, h, step), h - 1).astype(np.float64)
    cols = np.append(np.arange(0, w, step), w - 1).astype(np.float64)
    grid = np.stack(np.meshgrid(cols, rows), axis=-1).reshape(-1, 2)
    ideal = pixel_to_ideal(camera, grid)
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
    fall = falloff_map(camera, shape, settings.optics.falloff_exponent)
    return grey * fall * np.float32(settings.sensor.e_per_dn)


def bloom(e: FloatArray, full_well: float) -> None:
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


def digitise(e: FloatArray, sensor: Sensor) -> NDArray[np.uint8]:
    """Electrons → grey levels: black level added, rounded, clipped to 0-255 (8 bits)."""
    dn = e / sensor.e_per_dn + sensor.black_level_dn
    return np.clip(np.rint(dn), 0, 255).astype(np.uint8)


def noisy(expected: FloatArray, sensor: Sensor, rng: np.random.Generator) -> FloatArray:
    """A photon-noise (Poisson) and read-noise (Gaussian) realisation of ``expected`` electrons."""
    e = rng.poisson(np.maximum(expected, 0.0)).astype(np.float64)
    if sensor.read_noise_e > 0:
        e += rng.normal(0.0, sensor.read_noise_e, e.shape)
    return e
