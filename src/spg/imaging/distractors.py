"""The scene behind the targets: a dark background and the distractors of §6.3 and §9.3-9.5.

Distractors are drawn in pixel coordinates (the renderer does not model their 3-D shape):

* :class:`DiffuseSurface` — a polygon of uniform diffuse brightness (the black-painted frame,
  a wall, skin), well below target brightness under retro-reflective lighting.
* :class:`GlossyReflection` — an elongated specular highlight such as the varnished wood of the
  chair's seat and backrest (§9.3): bright, but long and thin.
* :class:`SunPatch` — sunlight from a window (§9.5): large and usually saturating.

Levels are grey levels above the black level for an unvignetted pixel; they may exceed the
8-bit range (then the pixel saturates and, past the full well, blooms).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from spg.errors import InputError
from spg.geometry.validate import FloatArray, as_array

__all__ = [
    "DiffuseSurface",
    "Distractor",
    "GlossyReflection",
    "SunPatch",
    "distractor_boxes",
    "draw_distractors",
    "random_distractors",
]

_SHIFT = 4  # cv2 sub-pixel bits for polygon vertices


def _level(value: float, name: str) -> float:
    if not math.isfinite(value) or value < 0:
        raise InputError(f"must be a grey level ≥ 0, got {value}", field=name)
    return float(value)


def _polygon(points: ArrayLike, name: str) -> FloatArray:
    p = as_array(points, (None, 2), name)
    if p.shape[0] < 3:
        raise InputError("a polygon needs at least 3 vertices", field=name)
    return p


#: Largest edge softness of a sun patch, pixels.
MAX_SOFTNESS_PX = 100.0


@dataclass(frozen=True)
class DiffuseSurface:
    """A polygon ``(N, 2)`` of pixel vertices ``(column, row)`` at ``level`` grey levels."""

    polygon: FloatArray
    level: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "polygon", _polygon(self.polygon, "polygon"))
        object.__setattr__(self, "level", _level(self.level, "level"))


@dataclass(frozen=True)
class GlossyReflection:
    """A specular streak: centre ``(column, row)``, length and width (px), angle (deg), level."""

    centre: tuple[float, float]
    length: float
    width: float
    angle_deg: float
    level: float

    def __post_init__(self) -> None:
        for name in ("length", "width"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise InputError(f"must be a positive number of pixels, got {value}", field=name)
        if not all(math.isfinite(v) for v in (*self.centre, self.angle_deg)):
            raise InputError("centre and angle must be finite", field="centre")
        object.__setattr__(self, "level", _level(self.level, "level"))


@dataclass(frozen=True)
class SunPatch:
    """A sunlit polygon ``(N, 2)`` (pixels) at ``level`` grey levels, soft edges (σ, pixels)."""

    polygon: FloatArray
    level: float
    softness: float = 2.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "polygon", _polygon(self.polygon, "polygon"))
        object.__setattr__(self, "level", _level(self.level, "level"))
        if not math.isfinite(self.softness) or not 0 <= self.softness <= MAX_SOFTNESS_PX:
            # The edge blur's kernel spans a few times the softness: 1e9 once asked OpenCV
            # for 8.6 GB.
            raise InputError(
                f"must be within 0..{MAX_SOFTNESS_PX:g} pixels, got {self.softness}",
                field="softness",
            )


Distractor = DiffuseSurface | GlossyReflection | SunPatch


def _fill(shape: tuple[int, int], polygon: FloatArray) -> NDArray[np.float32]:
    mask = np.zeros(shape, dtype=np.uint8)
    pts = np.rint(polygon * (1 << _SHIFT)).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(mask, [pts], 255, lineType=cv2.LINE_AA, shift=_SHIFT)
    return mask.astype(np.float32) / 255.0


def _streak(shape: tuple[int, int], g: GlossyReflection) -> NDArray[np.float32]:
    """Flat-topped elliptical highlight with a one-pixel soft edge."""
    h, w = shape
    a = math.radians(g.angle_deg)
    half = 0.5 * g.length + 2.0
    x0, x1 = max(int(g.centre[0] - half), 0), min(int(g.centre[0] + half) + 1, w)
    y0, y1 = max(int(g.centre[1] - half), 0), min(int(g.centre[1] + half) + 1, h)
    out = np.zeros(shape, dtype=np.float32)
    if x0 >= x1 or y0 >= y1:
        return out
    yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float64)
    dx, dy = xx - g.centre[0], yy - g.centre[1]
    u = dx * math.cos(a) + dy * math.sin(a)
    v = -dx * math.sin(a) + dy * math.cos(a)
    rho = np.sqrt((u / (0.5 * g.length)) ** 2 + (v / (0.5 * g.width)) ** 2)
    # Full inside ρ < 1 − ε, zero beyond 1 + ε, where ε spans about one pixel across the width.
    eps = min(0.5, 1.0 / g.width)
    out[y0:y1, x0:x1] = np.clip((1.0 + eps - rho) / (2 * eps), 0.0, 1.0).astype(np.float32)
    return out


def draw_distractors(
    shape: tuple[int, int], distractors: Sequence[Distractor], base: float
) -> NDArray[np.float32]:
    """Background grey levels ``(H, W)`` (above black, before vignetting).

    Surfaces and sun patches are painted over what is below them in list order; glossy
    highlights add to it.
    """
    out = np.full(shape, base, dtype=np.float32)
    for d in distractors:
        if isinstance(d, GlossyReflection):
            out += d.level * _streak(shape, d)
            continue
        m = _fill(shape, d.polygon)
        if isinstance(d, SunPatch) and d.softness > 0:
            m = np.asarray(cv2.GaussianBlur(m, (0, 0), d.softness), dtype=np.float32)
        out = out * (1 - m) + d.level * m
    return out


def distractor_boxes(distractors: Sequence[Distractor]) -> NDArray[np.int64]:
    """``(N, 4)`` pixel bounding boxes ``(left, top, width, height)`` of the distractors."""
    boxes = []
    for d in distractors:
        if isinstance(d, GlossyReflection):
            half = 0.5 * d.length
            lo = np.array(d.centre) - half
            hi = np.array(d.centre) + half
        else:
            pad = 3 * d.softness if isinstance(d, SunPatch) else 0.0
            lo = d.polygon.min(axis=0) - pad
            hi = d.polygon.max(axis=0) + pad
        lo_i = np.floor(lo).astype(np.int64)
        hi_i = np.ceil(hi).astype(np.int64)
        boxes.append([lo_i[0], lo_i[1], hi_i[0] - lo_i[0] + 1, hi_i[1] - lo_i[1] + 1])
    return np.array(boxes, dtype=np.int64).reshape(-1, 4)


def _overlaps(box: NDArray[np.int64], others: NDArray[np.int64], margin: int) -> bool:
    if others.size == 0:
        return False
    x0, y0, w, h = box
    return bool(
        np.any(
            (others[:, 0] < x0 + w + margin)
            & (others[:, 0] + others[:, 2] + margin > x0)
            & (others[:, 1] < y0 + h + margin)
            & (others[:, 1] + others[:, 3] + margin > y0)
        )
    )


def random_distractors(
    rng: np.random.Generator,
    width: int,
    height: int,
    *,
    avoid: ArrayLike = (),
    surfaces: int = 3,
    glossy: int = 2,
    sun: bool = True,
    margin: int = 6,
) -> tuple[Distractor, ...]:
    """A plausible set of distractors that keeps clear of the boxes in ``avoid``.

    Diffuse surfaces are 10-35 grey levels, glossy streaks 40-90 px long at 120-230 grey
    levels, the sun patch 70-140 px across at 400 (saturating).  A shape that would come within
    ``margin`` pixels of an ``avoid`` box (``(N, 4)`` left, top, width, height) is redrawn
    (for the sun patch, the reach of its blooming — half its height above and below — counts
    too), and bright shapes keep clear of each other; after 50 tries a shape is left out.
    """
    clear = [np.asarray(b, dtype=np.int64) for b in np.asarray(avoid).reshape(-1, 4)]
    out: list[Distractor] = []

    def place(make: Callable[[], Distractor]) -> None:
        for _ in range(50):
            d = make()
            box = distractor_boxes([d])[0]
            if isinstance(d, SunPatch):
                # A saturating patch blooms up and down its columns: keep targets clear of that.
                box = box + np.array([0, -box[3] // 2, 0, box[3]])
            if not _overlaps(box, np.array(clear).reshape(-1, 4), margin):
                out.append(d)
                if not isinstance(d, DiffuseSurface):
                    # Bright shapes that touch make one blob whose block could cover a target.
                    clear.append(box)
                return

    def surface() -> DiffuseSurface:
        cx, cy = rng.uniform(0, width), rng.uniform(0, height)
        sx, sy = rng.uniform(20, 0.4 * width), rng.uniform(20, 0.4 * height)
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float) * [sx, sy] / 2
        corners += rng.normal(0, 4, corners.shape)
        return DiffuseSurface(corners + np.array([cx, cy]), float(rng.uniform(10, 35)))

    def streak() -> GlossyReflection:
        return GlossyReflection(
            (float(rng.uniform(0, width)), float(rng.uniform(0, height))),
            float(rng.uniform(40, 90)),
            float(rng.uniform(3, 7)),
            float(rng.uniform(0, 180)),
            float(rng.uniform(120, 230)),
        )

    def patch() -> SunPatch:
        cx, cy = rng.uniform(0, width), rng.uniform(0, height)
        size = rng.uniform(70, 140)
        angle = rng.uniform(0, np.pi)
        base = np.array([[-1, -0.6], [1, -0.6], [1, 0.6], [-1, 0.6]]) * size / 2
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        return SunPatch(base @ rot.T + np.array([cx, cy]), 400.0, 2.0)

    for _ in range(surfaces):
        place(surface)
    for _ in range(glossy):
        place(streak)
    if sun:
        place(patch)
    return tuple(out)
