"""Global thresholding through a look-up table, as the MVP-AT's input LUT did it (§4.2.3, §9.5).

Conventions
-----------
* A pixel with grey value ``g`` is a *target* pixel at threshold ``t`` when ``g ≥ t`` (bright
  polarity, the thesis' retro-reflective targets) or ``g ≤ t`` (dark polarity, e.g. the "black
  hole" targets of §6.3).  The binary view holds 255 for target pixels and 0 elsewhere.
* The *weight* of a pixel in the centre of gravity is ``max(g − t, 0)`` (bright) or
  ``max(t − g, 0)`` (dark): the threshold subtracted and negative values set to zero (§4.3.1).

The thesis' operator chose t by eye from the binary view (§4.2.3); :func:`suggest_threshold`
offers two automatic starting points: Otsu's histogram split and the middle of the longest
*target-count plateau* (the range of t over which the number of accepted targets stays the same,
which is what the operator looks for).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import cv2
import numpy as np
from numpy.typing import NDArray

from spg.errors import InputError
from spg.imaging._checks import GreyImage, as_grey, check_level, check_threshold
from spg.imaging.methods import Polarity, ThresholdMethod

__all__ = [
    "Polarity",
    "ThresholdMethod",
    "ThresholdSuggestion",
    "ThresholdTable",
    "binary_view",
    "remap_gain_offset",
    "suggest_threshold",
    "target_count_curve",
    "threshold_lut",
    "weight_lut",
]


_LEVELS = np.arange(256, dtype=np.int64)
# Row t of these tables is the weight max(g − t, 0) (bright) or max(t − g, 0) (dark) for every g:
# a constant 256 × 256 table, so that centring needs one gather instead of subtract-and-clip.
_WEIGHTS_BRIGHT = np.maximum(_LEVELS[None, :] - _LEVELS[:, None], 0).astype(np.float64)
_WEIGHTS_DARK = np.ascontiguousarray(_WEIGHTS_BRIGHT.T)
_WEIGHTS_BRIGHT.setflags(write=False)
_WEIGHTS_DARK.setflags(write=False)


def threshold_lut(threshold: int, polarity: Polarity = Polarity.BRIGHT) -> NDArray[np.uint8]:
    """The ILUT of Fig. 4.2: ``(256,)`` uint8, 255 for target grey levels and 0 for the rest."""
    t = check_threshold(threshold)
    target = _LEVELS >= t if polarity is Polarity.BRIGHT else _LEVELS <= t
    lut: NDArray[np.uint8] = np.where(target, 255, 0).astype(np.uint8)
    return lut


def weight_lut(threshold: int, polarity: Polarity = Polarity.BRIGHT) -> NDArray[np.float64]:
    """``(256,)`` float64 centring weights ``max(g − t, 0)`` (bright) or ``max(t − g, 0)``, §4.3.1.

    The array is read-only and shared; do not modify it.
    """
    t = check_threshold(threshold)
    table = _WEIGHTS_BRIGHT if polarity is Polarity.BRIGHT else _WEIGHTS_DARK
    return table[t]


def binary_view(
    image: GreyImage, threshold: int, polarity: Polarity = Polarity.BRIGHT
) -> NDArray[np.uint8]:
    """The thresholded ("binary") image for threshold t: ``(H, W)`` uint8 of 0 and 255 (§4.2.3).

    The same mapping as :func:`threshold_lut` (the thesis' ILUT), computed with
    ``cv2.threshold``, which is several times faster than a table look-up on large images.
    """
    grey = as_grey(image)
    t = check_threshold(threshold)
    if polarity is Polarity.BRIGHT:  # g ≥ t  ⟺  g > t − 1
        _, out = cv2.threshold(grey, t - 1, 255, cv2.THRESH_BINARY)
    else:  # g ≤ t  ⟺  not g > t
        _, out = cv2.threshold(grey, t, 255, cv2.THRESH_BINARY_INV)
    return np.asarray(out, dtype=np.uint8)


def remap_gain_offset(image: GreyImage, gain: float, offset: float = 0.0) -> GreyImage:
    """Re-digitise an image over another input range, as the MVP's gain and offset did (§9.5).

    ``out = clip(round((g − offset) · gain), 0, 255)``: a gain below one with a raised offset
    simulates stopping down the aperture for thresholding (only the brightest targets stay
    bright); a gain above one brings back dark objects for identification.

    Parameters
    ----------
    image : (H, W) uint8
    gain : float
        Positive scale factor on the offset-corrected grey value.
    offset : float
        Grey level subtracted before scaling, 0-255.
    """
    grey = as_grey(image)
    if not math.isfinite(gain) or gain <= 0:
        raise InputError(f"must be a positive finite factor, got {gain}", field="gain")
    if not math.isfinite(offset) or not 0 <= offset <= 255:
        raise InputError(f"must be a grey level in 0-255, got {offset}", field="offset")
    lut = np.clip(np.rint((_LEVELS - offset) * gain), 0, 255).astype(np.uint8)
    return np.asarray(cv2.LUT(grey, lut), dtype=np.uint8)


@dataclass(frozen=True)
class ThresholdSuggestion:
    """A suggested threshold and the evidence for it.

    Attributes
    ----------
    threshold : int
        The suggested t (target pixels are ``g ≥ t``, or ``g ≤ t`` for dark polarity).
    method : ThresholdMethod
    counts : (256,) ndarray of int64
        Number of accepted targets at each t (only for PLATEAU; empty otherwise).
    plateau : tuple of int
        First and last t of the chosen plateau (PLATEAU), or ``(t, t)``.
    """

    threshold: int
    method: ThresholdMethod
    counts: NDArray[np.int64] = field(repr=False)
    plateau: tuple[int, int]


#: Largest share of an image's pixels a threshold may keep and still be searched for targets.
MAX_TARGET_FRACTION = 0.25


def target_count_curve(
    image: GreyImage,
    polarity: Polarity = Polarity.BRIGHT,
    *,
    min_size: tuple[int, int] = (1, 1),
    max_size: tuple[int, int] | None = None,
) -> NDArray[np.int64]:
    """Number of targets passing the size gate for every threshold ``t = 0 … 255``, ``(256,)``.

    A target here is an 8-connected component of the binary view whose extent (width, height)
    lies within ``min_size`` … ``max_size`` pixels.  A threshold that keeps more than
    :data:`MAX_TARGET_FRACTION` of the pixels finds background, not targets: it counts 0 and is
    not searched, which bounds the work on a pathological image (a one-pixel checkerboard of
    2048² pixels once took 50 s).
    """
    # Imported here: search depends on this module for the LUT.
    from spg.imaging.search import SizeGate, search_components

    grey = as_grey(image)
    gate = SizeGate.from_sizes(min_size, max_size)
    counts = np.zeros(256, dtype=np.int64)
    histogram = np.bincount(grey.ravel(), minlength=256)
    present = np.flatnonzero(histogram)
    # Pixels in the binary view at each threshold (BRIGHT: value ≥ t; DARK: value ≤ t).
    kept = np.cumsum(histogram[::-1])[::-1] if polarity is Polarity.BRIGHT else np.cumsum(histogram)
    too_many = kept > MAX_TARGET_FRACTION * grey.size
    levels = range(256) if polarity is Polarity.BRIGHT else range(255, -1, -1)
    extreme = int(present[-1] if polarity is Polarity.BRIGHT else present[0])
    for t in levels:
        if (polarity is Polarity.BRIGHT and t > extreme) or (
            polarity is Polarity.DARK and t < extreme
        ):
            break  # no pixel reaches t: zero targets from here on
        if too_many[t]:
            continue
        counts[t] = search_components(binary_view(grey, t, polarity), gate).boxes.shape[0]
    return counts


def suggest_threshold(
    image: GreyImage,
    method: ThresholdMethod = ThresholdMethod.PLATEAU,
    polarity: Polarity = Polarity.BRIGHT,
    *,
    min_size: tuple[int, int] = (1, 1),
    max_size: tuple[int, int] | None = None,
) -> ThresholdSuggestion:
    """Suggest a threshold for an image, as a starting point for the operator (§4.2.3, §9.5).

    Parameters
    ----------
    image : (H, W) uint8
    method : ThresholdMethod
        OTSU: Otsu's between-class-variance split of the histogram (cv2).  PLATEAU: the middle of
        the longest run of thresholds over which the number of size-gated targets is constant and
        non-zero (ties: the run with more targets, then the brighter run).
    polarity : Polarity
    min_size, max_size : (int, int)
        The size gate (width, height) applied when counting targets (PLATEAU only).

    Raises
    ------
    InputError
        When the image is uniform (Otsu has nothing to split) or no threshold gives any target.
    """
    grey = as_grey(image)
    if int(grey.min()) == int(grey.max()):
        raise InputError("the image is uniform: no threshold separates targets", field="image")
    if method is ThresholdMethod.OTSU:
        oriented = grey if polarity is Polarity.BRIGHT else cv2.bitwise_not(grey)
        split, _ = cv2.threshold(oriented, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
        # cv2 marks g > split; our convention is g ≥ t.
        t = min(int(split) + 1, 255)
        if polarity is Polarity.DARK:
            t = 255 - t
        return ThresholdSuggestion(t, method, np.zeros(0, dtype=np.int64), (t, t))
    counts = target_count_curve(grey, polarity, min_size=min_size, max_size=max_size)
    best: tuple[int, int, int, int, int] | None = None  # (length, count, brightness, lo, hi)
    t = 0
    while t < 256:
        run_end = t
        while run_end + 1 < 256 and counts[run_end + 1] == counts[t]:
            run_end += 1
        if counts[t] > 0:
            brightness = run_end if polarity is Polarity.BRIGHT else -t
            key = (run_end - t + 1, int(counts[t]), brightness, t, run_end)
            if best is None or key[:3] > best[:3]:
                best = key
        t = run_end + 1
    if best is None:
        raise InputError("no threshold gives a target that passes the size gate", field="image")
    lo, hi = best[3], best[4]
    return ThresholdSuggestion((lo + hi) // 2, method, counts, (lo, hi))


@dataclass(frozen=True)
class ThresholdTable:
    """Per-camera default thresholds (§9.5: preset values confirmed by the operator).

    Parameters
    ----------
    defaults : mapping of str to int
        Camera name → threshold 0-255.
    fallback : int, optional
        Used for a camera without its own entry; ``None`` makes such a camera an error.
    """

    defaults: Mapping[str, int]
    fallback: int | None = None

    def __post_init__(self) -> None:
        checked = {str(k): check_level(v, f"defaults[{k}]") for k, v in self.defaults.items()}
        object.__setattr__(self, "defaults", MappingProxyType(checked))
        if self.fallback is not None:
            object.__setattr__(self, "fallback", check_level(self.fallback, "fallback"))

    def for_camera(self, name: str) -> int:
        """The threshold for camera ``name``."""
        if name in self.defaults:
            return self.defaults[name]
        if self.fallback is None:
            raise InputError(f"no default threshold for camera {name!r}", field="thresholds")
        return self.fallback
