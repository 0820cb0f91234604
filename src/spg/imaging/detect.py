"""One call from a grey image to its targets: threshold, search, centre, refine, flag (§4.3.1).

This is what ``spg detect`` runs and what the calibration and positioning stages call::

    detection = detect(image, DetectOptions(threshold=120, gate=SizeGate(2, 2, 15, 15)))
    detection.targets.xy        # (K, 2) centres (column, row), pixels

The threshold is either given (the operator's or a camera's preset, §9.5) or suggested from the
image (:func:`spg.imaging.threshold.suggest_threshold`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from spg.imaging._checks import GreyImage, as_grey, check_threshold
from spg.imaging._pairs import touching_pairs
from spg.imaging.centroid import BlockMoments, block_moments
from spg.imaging.refine import NoiseModel, RefineMethod, refine_gaussian
from spg.imaging.runs import label_image, overlapping
from spg.imaging.search import Extents, SearchMethod, SizeGate, search, select_components
from spg.imaging.targets import FlagRules, TargetList, flag_targets
from spg.imaging.threshold import Polarity, ThresholdMethod, binary_view, suggest_threshold

__all__ = ["DetectOptions", "Detection", "detect"]


@dataclass(frozen=True)
class DetectOptions:
    """How to detect targets.

    Parameters
    ----------
    threshold : int, optional
        Grey level t (0-255); ``None`` suggests one with ``auto``.
    auto : ThresholdMethod
        The suggestion method used when ``threshold`` is None.
    polarity : Polarity
    gate : SizeGate
        Preset target sizes.
    method : SearchMethod
        The thesis' chain-code search, or a fast path: component labelling by runs, which
        centres the targets in the same pass (COMPONENTS, the default and the fastest), or
        OpenCV border following (CONTOURS); all give the same targets and centres.
    refine : RefineMethod
        NONE: the thesis' weighted centre of gravity.  GAUSSIAN: least-squares refinement.
    noise : NoiseModel, optional
        Weights the refinement (ignored without refinement).
    rules : FlagRules
    """

    threshold: int | None = None
    auto: ThresholdMethod = ThresholdMethod.PLATEAU
    polarity: Polarity = Polarity.BRIGHT
    gate: SizeGate = field(default_factory=SizeGate)
    method: SearchMethod = SearchMethod.COMPONENTS
    refine: RefineMethod = RefineMethod.NONE
    noise: NoiseModel | None = None
    rules: FlagRules = field(default_factory=FlagRules)

    def __post_init__(self) -> None:
        if self.threshold is not None:
            object.__setattr__(self, "threshold", check_threshold(self.threshold))


@dataclass(frozen=True)
class Detection:
    """Targets found on one image.

    Attributes
    ----------
    threshold : int
        The threshold used.
    threshold_source : str
        ``"given"``, or the suggestion method's name (``"otsu"``, ``"plateau"``).
    polarity : Polarity
    method : SearchMethod
    refine : RefineMethod
        The refinement asked for; ``targets.refined`` says where it was used.
    targets : TargetList
    rejected : (M, 4) int64
        Extents discarded by the size gate.
    shape : (int, int)
        Image ``(rows, columns)``.
    """

    threshold: int
    threshold_source: str
    polarity: Polarity
    method: SearchMethod
    refine: RefineMethod
    targets: TargetList
    rejected: NDArray[np.int64]
    shape: tuple[int, int]

    def as_dict(self) -> dict[str, object]:
        """The JSON form: ``threshold``, ``targets`` (records), ``method`` and the rest."""
        return {
            "threshold": self.threshold,
            "threshold_source": self.threshold_source,
            "polarity": self.polarity.value,
            "method": self.method.value,
            "refine": self.refine.value,
            "image": {"width": self.shape[1], "height": self.shape[0]},
            "targets": self.targets.as_dicts(),
            "rejected": len(self.rejected),
        }


def detect(image: GreyImage, options: DetectOptions | None = None) -> Detection:
    """Find and centre the targets on a grey image (§4.2.3, §4.3.1).

    Parameters
    ----------
    image : (H, W) uint8
    options : DetectOptions, optional

    Returns
    -------
    Detection
    """
    opts = options or DetectOptions()
    grey = as_grey(image)
    if opts.threshold is None:
        suggestion = suggest_threshold(
            grey,
            opts.auto,
            opts.polarity,
            min_size=(opts.gate.min_width, opts.gate.min_height),
            max_size=None
            if opts.gate.max_width is None or opts.gate.max_height is None
            else (opts.gate.max_width, opts.gate.max_height),
        )
        t, source = suggestion.threshold, opts.auto.value
    else:
        t, source = opts.threshold, "given"
    touching = None
    if opts.method is SearchMethod.COMPONENTS:
        extents, moments, touching = _labelled(grey, t, opts.polarity, opts.gate)
    else:
        extents = search(binary_view(grey, t, opts.polarity), opts.method, opts.gate)
        moments = _moments(grey, extents.boxes, t, opts.polarity)
    boxes = extents.boxes
    saturated_level = 255 if opts.polarity is Polarity.BRIGHT else 0
    flags = flag_targets(
        boxes,
        moments.area,
        moments.peak,
        moments.sum == 0,
        grey.shape,
        saturated_level,
        opts.rules,
        touching,
    )
    xy = moments.xy
    refined = np.zeros(len(boxes), dtype=bool)
    if opts.refine is RefineMethod.GAUSSIAN and len(boxes):
        half = np.column_stack([(boxes[:, 2] + 1) // 2 + 2, (boxes[:, 3] + 1) // 2 + 2])
        fit = refine_gaussian(grey, moments.xy, half, noise=opts.noise, polarity=opts.polarity)
        xy = fit.xy
        refined = fit.accepted
    targets = TargetList(
        xy=xy,
        boxes=boxes,
        area=moments.area,
        sum=moments.sum,
        peak=moments.peak,
        flags=flags,
        refined=refined,
        xy_cog=moments.xy,
    )
    return Detection(
        threshold=t,
        threshold_source=source,
        polarity=opts.polarity,
        method=opts.method,
        refine=opts.refine,
        targets=targets,
        rejected=extents.rejected,
        shape=(int(grey.shape[0]), int(grey.shape[1])),
    )


#: Below this many targets one padded stack is cheapest whatever the block sizes.
_GROUPED_FROM = 256


def _moments(grey: GreyImage, boxes: NDArray[np.int64], t: int, polarity: Polarity) -> BlockMoments:
    """:func:`~spg.imaging.centroid.block_moments` of many targets, the large blocks apart.

    The centring stacks every block padded to the largest one; a few tall or wide blocks among
    many (a large image, targets at several distances) would multiply the pixels it reads.  From
    :data:`_GROUPED_FROM` targets on, the blocks up to the 90th percentile of height and width
    are centred in one stack and the larger ones in another, when that reads at most two thirds
    of the pixels: the cost stays linear in the target pixels.  Every block is centred alone
    either way; the figures are the same.
    """
    k = len(boxes)
    if k < _GROUPED_FROM:
        return block_moments(grey, boxes, t, polarity)
    h, w = boxes[:, 3], boxes[:, 2]
    h90, w90 = np.percentile(h, 90), np.percentile(w, 90)
    regular = (h <= h90) & (w <= w90)
    large = np.flatnonzero(~regular)
    small = np.flatnonzero(regular)
    padded = k * int(h.max()) * int(w.max())
    grouped = small.size * int(h[small].max()) * int(w[small].max())
    if large.size:
        grouped += large.size * int(h[large].max()) * int(w[large].max())
    if not large.size or 3 * grouped > 2 * padded:
        return block_moments(grey, boxes, t, polarity)
    xy = np.empty((k, 2))
    total = np.empty(k)
    area = np.empty(k, dtype=np.int64)
    peak = np.empty(k, dtype=np.int64)
    for members in (small, large):
        part = block_moments(grey, boxes[members], t, polarity)
        xy[members] = part.xy
        total[members] = part.sum
        area[members] = part.area
        peak[members] = part.peak
    return BlockMoments(xy, total, area, peak)


def _labelled(
    grey: GreyImage, t: int, polarity: Polarity, gate: SizeGate
) -> tuple[Extents, BlockMoments, NDArray[np.bool_]]:
    """Search and centre in one pass over the target pixels (the COMPONENTS path).

    The labelling adds up each component's centring sums over its own pixels
    (:func:`~spg.imaging.runs.label_image`: the native one-pass kernel, or thresholding and
    :func:`~spg.imaging.runs.label_components`).  Over a target's extent that is the §4.3.1
    block sum whenever no other component has pixels there, which only a component whose
    extent overlaps another's can have: those targets alone are centred on their blocks
    (:func:`~spg.imaging.centroid.block_moments`).  Both are exact sums of whole numbers, so
    the centres are bit for bit those of the block centring.  One search for neighbouring
    extents serves the nesting, the overlaps and the MERGED flag (returned: which accepted
    extents touch another).
    """
    comps = label_image(grey, t, polarity)
    pairs = touching_pairs(comps.boxes)
    extents, accepted = select_components(comps, gate, pairs)
    if (
        comps.sum is None
        or comps.sum_x is None
        or comps.sum_y is None
        or comps.plain_x is None
        or comps.plain_y is None
        or comps.peak is None
    ):
        raise RuntimeError("labelling with a grey image gave no centring sums")
    total = comps.sum[accepted]
    area = comps.area[accepted]
    with np.errstate(invalid="ignore", divide="ignore"):
        x = np.where(total > 0, comps.sum_x[accepted] / total, comps.plain_x[accepted] / area)
        y = np.where(total > 0, comps.sum_y[accepted] / total, comps.plain_y[accepted] / area)
    moments = BlockMoments(np.column_stack([x, y]), total, area, comps.peak[accepted])
    crowded = np.flatnonzero(overlapping(pairs, comps.boxes)[accepted])
    if crowded.size:
        block = block_moments(grey, extents.boxes[crowded], t, polarity)
        moments.xy[crowded] = block.xy
        moments.sum[crowded] = block.sum
        moments.area[crowded] = block.area
        moments.peak[crowded] = block.peak
    # The accepted extents touching another accepted one.
    place = np.full(comps.area.size, -1)
    place[accepted] = np.arange(accepted.size)
    i, j = place[pairs[0]], place[pairs[1]]
    both = (i >= 0) & (j >= 0)
    touching = np.zeros(accepted.size, dtype=bool)
    touching[i[both]] = True
    touching[j[both]] = True
    return extents, moments, touching
