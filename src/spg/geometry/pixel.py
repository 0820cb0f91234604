"""Pixel ↔ image-millimetre coordinates (Eq. 2.52-2.53).

Pixel coordinates are ``(column, row)`` with the centre of the top-left pixel at ``(0, 0)``:
pixel *i* covers ``[i − 0.5, i + 0.5)``.  Image coordinates ``image_mm`` are ``(x, y)`` in
millimetres on the chip with +x to the right and +y up (a positive, as in Fig. 2.3):

    x_mm = (column − cx) · sh        (Eq. 2.52)
    y_mm = (cy − row) · sv           (Eq. 2.53)

The thesis takes ``cx = h/2`` and ``cy = v/2``; any origin may be configured.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spg.errors import InputError
from spg.geometry.validate import FloatArray, as_array

__all__ = ["MAX_RASTER_SIDE", "PixelGeometry"]


#: The largest raster side (and pixel origin) accepted, pixels: far above any camera.
MAX_RASTER_SIDE = 100_000


@dataclass(frozen=True)
class PixelGeometry:
    """The digital image's raster: pixel scales, origin and size.

    Parameters
    ----------
    sh, sv : float
        Horizontal and vertical image-pixel size, mm per pixel (aspect ratio ``sh/sv``).
    cx, cy : float
        Pixel coordinates (column, row) of the image-coordinate origin.
    width, height : int
        Image size in pixels (columns, rows).
    """

    sh: float
    sv: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("sh", "sv"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise InputError(f"must be a positive pixel size in mm, got {value}", field=name)
        for name in ("cx", "cy"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise InputError("must be finite", field=name)
            if abs(value) > MAX_RASTER_SIDE:
                raise InputError(
                    f"must be within ±{MAX_RASTER_SIDE} pixels, got {value:g}", field=name
                )
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or value <= 0:
                raise InputError(f"must be a positive number of pixels, got {value}", field=name)
            if value > MAX_RASTER_SIDE:
                raise InputError(
                    f"must be at most {MAX_RASTER_SIDE} pixels, got {value}", field=name
                )

    @classmethod
    def centred(cls, sh: float, sv: float, width: int, height: int) -> PixelGeometry:
        """The thesis' choice: origin at ``(h/2, v/2)`` (Eq. 2.52-2.53)."""
        return cls(sh=sh, sv=sv, cx=width / 2.0, cy=height / 2.0, width=width, height=height)

    @classmethod
    def from_chip(
        cls, chip_w_mm: float, chip_h_mm: float, width: int, height: int
    ) -> PixelGeometry:
        """Scales from the chip size divided by the pixel count (§2.4), origin centred."""
        return cls.centred(chip_w_mm / width, chip_h_mm / height, width, height)

    @property
    def aspect_ratio(self) -> float:
        """``sh / sv`` (§2.4)."""
        return self.sh / self.sv

    def to_image_mm(self, pixel: FloatArray) -> FloatArray:
        """Convert ``(N, 2)`` pixel ``(column, row)`` to image mm ``(x, y)``, Eq. 2.52-2.53."""
        p = as_array(pixel, (None, 2), "pixel")
        out = np.empty_like(p)
        out[:, 0] = (p[:, 0] - self.cx) * self.sh
        out[:, 1] = (self.cy - p[:, 1]) * self.sv
        return out

    def to_pixel(self, image_mm: FloatArray) -> FloatArray:
        """Convert ``(N, 2)`` image mm ``(x, y)`` to ``(N, 2)`` pixel ``(column, row)``."""
        q = as_array(image_mm, (None, 2), "image_mm")
        out = np.empty_like(q)
        out[:, 0] = q[:, 0] / self.sh + self.cx
        out[:, 1] = self.cy - q[:, 1] / self.sv
        return out

    def contains(self, pixel: FloatArray, margin: float = 0.0) -> np.ndarray:
        """Boolean ``(N,)``: which positions lie inside the image by at least ``margin`` px."""
        p = as_array(pixel, (None, 2), "pixel")
        return (
            (p[:, 0] >= -0.5 + margin)
            & (p[:, 0] <= self.width - 0.5 - margin)
            & (p[:, 1] >= -0.5 + margin)
            & (p[:, 1] <= self.height - 0.5 - margin)
        )
