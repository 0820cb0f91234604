"""The per-target record of a detection: position, extent, weights and quality flags.

Positions are ``(x, y) = (column, row)`` in pixels with the centre of the top-left pixel at
``(0, 0)`` (:mod:`spg.geometry.pixel`); extents are ``(left, top, width, height)`` in whole pixels.
"""

from __future__ import annotations

import enum
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from spg.imaging._pairs import pairs_by_column

__all__ = ["FlagRules", "Target", "TargetFlag", "TargetList", "flag_targets"]


class TargetFlag(enum.IntFlag):
    """Why a target's centre may deserve less trust."""

    NONE = 0
    #: The extent touches the image edge: part of the target may be cut off.
    TOUCHES_BORDER = 1
    #: At least one pixel is at the end of the grey scale (255, or 0 for dark targets).
    SATURATED = 2
    #: The extent is much longer one way than the other (a streak, or two targets in a row).
    ELONGATED = 4
    #: The target fills too little of its extent, or its extent touches another's: two targets,
    #: or a target and a reflection, may have run together.
    MERGED = 8
    #: Every target pixel is exactly at the threshold: the weights sum to zero and the centre is
    #: the plain mean of the target pixels.
    ZERO_SUM = 16

    def names(self) -> list[str]:
        """The set flags' names in lower case (``["saturated", "merged"]``)."""
        return [f.name.lower() for f in TargetFlag if f.value and f in self and f.name]


@dataclass(frozen=True)
class FlagRules:
    """Limits for the shape flags.

    Parameters
    ----------
    elongation : float
        ELONGATED when ``max(width, height) > elongation · min(width, height)``.
    fill : float
        MERGED when ``area / (width · height)`` is below this (a filled ellipse fills π/4 ≈ 0.79
        of its extent; two discs touching diagonally fill about half).
    """

    elongation: float = 2.5
    fill: float = 0.45


@dataclass(frozen=True)
class Target:
    """One detected target.

    Attributes
    ----------
    x, y : float
        Sub-pixel centre (column, row), pixels.
    left, top, width, height : int
        Extent (bounding block) in pixels.
    area : int
        Target pixels (at or beyond the threshold) in the extent.
    sum : float
        Σ of the centring weights (grey levels above the threshold).
    peak : int
        Most extreme grey value in the extent.
    flags : TargetFlag
    refined : bool
        True when the centre comes from the least-squares refinement, False for the thesis'
        weighted centre of gravity.
    """

    x: float
    y: float
    left: int
    top: int
    width: int
    height: int
    area: int
    sum: float
    peak: int
    flags: TargetFlag
    refined: bool = False

    def as_dict(self) -> dict[str, object]:
        """The JSON record ``{x, y, width, height, area, sum, peak, flags, …}``."""
        return {
            "x": self.x,
            "y": self.y,
            "width": self.width,
            "height": self.height,
            "left": self.left,
            "top": self.top,
            "area": self.area,
            "sum": self.sum,
            "peak": self.peak,
            "flags": self.flags.names(),
            "refined": self.refined,
        }


@dataclass(frozen=True)
class TargetList:
    """K detected targets as arrays (the hot-path form); index or iterate for :class:`Target`.

    Attributes
    ----------
    xy : (K, 2) float64
        Centres (column, row), pixels.
    boxes : (K, 4) int64
        Extents ``(left, top, width, height)``.
    area : (K,) int64
    sum : (K,) float64
    peak : (K,) int64
    flags : (K,) int64
        :class:`TargetFlag` bits.
    refined : (K,) bool
    xy_cog : (K, 2) float64
        The weighted centre of gravity, kept beside a refined ``xy``.
    """

    xy: NDArray[np.float64]
    boxes: NDArray[np.int64]
    area: NDArray[np.int64]
    sum: NDArray[np.float64]
    peak: NDArray[np.int64]
    flags: NDArray[np.int64]
    refined: NDArray[np.bool_]
    xy_cog: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.xy.shape[0])

    def __getitem__(self, i: int) -> Target:
        x0, y0, w, h = (int(v) for v in self.boxes[i])
        return Target(
            x=float(self.xy[i, 0]),
            y=float(self.xy[i, 1]),
            left=x0,
            top=y0,
            width=w,
            height=h,
            area=int(self.area[i]),
            sum=float(self.sum[i]),
            peak=int(self.peak[i]),
            flags=TargetFlag(int(self.flags[i])),
            refined=bool(self.refined[i]),
        )

    def __iter__(self) -> Iterator[Target]:
        return (self[i] for i in range(len(self)))

    def as_dicts(self) -> list[dict[str, object]]:
        """One JSON record per target."""
        return [t.as_dict() for t in self]


def flag_targets(
    boxes: NDArray[np.int64],
    area: NDArray[np.int64],
    peak: NDArray[np.int64],
    zero_sum: NDArray[np.bool_],
    shape: tuple[int, int],
    saturated_level: int,
    rules: FlagRules | None = None,
    touching: NDArray[np.bool_] | None = None,
) -> NDArray[np.int64]:
    """The :class:`TargetFlag` bits of each target, ``(K,)`` int64.

    Parameters
    ----------
    boxes : (K, 4) int64
        Extents.
    area, peak : (K,) int64
        Target pixel count and most extreme grey value per extent.
    zero_sum : (K,) bool
        Where the centring weights summed to zero.
    shape : (int, int)
        Image ``(rows, columns)``.
    saturated_level : int
        255 for bright targets, 0 for dark ones.
    rules : FlagRules, optional
    touching : (K,) bool, optional
        Which extents overlap or touch another's, where the caller knows already.
    """
    rules = rules or FlagRules()
    h, w = shape
    x0, y0, bw, bh = boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3]
    flags = np.zeros(boxes.shape[0], dtype=np.int64)
    border = (x0 == 0) | (y0 == 0) | (x0 + bw == w) | (y0 + bh == h)
    flags |= np.where(border, int(TargetFlag.TOUCHES_BORDER), 0)
    flags |= np.where(peak == saturated_level, int(TargetFlag.SATURATED), 0)
    longer, shorter = np.maximum(bw, bh), np.minimum(bw, bh)
    flags |= np.where(longer > rules.elongation * shorter, int(TargetFlag.ELONGATED), 0)
    sparse = area < rules.fill * bw * bh
    # Extents that overlap or touch (grown by one pixel) another's.
    if touching is None:
        touching = _touching(x0, y0, bw, bh)
    flags |= np.where(sparse | touching, int(TargetFlag.MERGED), 0)
    flags |= np.where(zero_sum, int(TargetFlag.ZERO_SUM), 0)
    return flags


def _touching(
    x0: NDArray[np.int64], y0: NDArray[np.int64], bw: NDArray[np.int64], bh: NDArray[np.int64]
) -> NDArray[np.bool_]:
    n = x0.shape[0]
    touching = np.zeros(n, dtype=bool)
    if n > 1:
        i, j = pairs_by_column(x0, np.arange(n), x0, x0 + bw)
        hit = (j != i) & (y0[j] <= y0[i] + bh[i]) & (y0[j] + bh[j] >= y0[i])
        touching[i[hit]] = True
        touching[j[hit]] = True
    return touching
