"""Correspondence of unnamed targets between calibrated cameras by geometry alone (§4.3.2).

The thesis' matcher intersects "a comprehensive combination" of targets and keeps the combination
with the smallest a-posteriori standard deviation ``σ̂0`` below a limit (0.010), three rays before
two.  It warns that a target seen by only two cameras can be matched wrongly when another target of
the second image lies near the same epipolar plane, and for that reason SPG did not use it (§4.3.2,
§9.6).  This module implements the matcher with the two safeguards the thesis' analysis calls for:

1. **Epipolar gating.**  A pair of detections in two images is a candidate only if each lies within
   ``epipolar_gate_mm`` of the other's epipolar line (computed from the cameras' ``P``).  Candidate
   combinations are the sets of detections, at most one per camera, that are pairwise gated;
   each is intersected and scored by ``σ̂0``.
2. **Two-ray matches only when unambiguous.**  Combinations of three or more rays are accepted
   greedily — more rays first, then smallest ``σ̂0`` — each detection used once.  Of the remaining
   detections, a two-ray match is accepted only if *neither* of its detections has another gated
   partner among the remaining detections of any camera: a point near the epipolar line of several
   points is reported as an :class:`Ambiguity` instead of being guessed.

Every candidate point must also lie in front of all its cameras (see :mod:`spg.identify.epipolar`).
Detections are observed image mm; they are corrected for distortion with each camera's
``undistort`` before the linear geometry is applied.
"""

from __future__ import annotations

import enum
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import InputError
from spg.geometry.camera import ProjectiveCamera
from spg.geometry.intersection import intersect
from spg.geometry.validate import FloatArray, as_array
from spg.identify.epipolar import epipolar_distance, fundamental_matrix, in_front

__all__ = [
    "Ambiguity",
    "AmbiguityKind",
    "MatchResult",
    "MatchSettings",
    "MatchedPoint",
    "match_targets",
]


@dataclass(frozen=True)
class MatchSettings:
    """Limits of the geometric matcher.

    Parameters
    ----------
    epipolar_gate_mm : float
        Largest distance of a detection from the epipolar line of its partner, ideal image mm.
        It also decides which detections compete for a two-ray match, so it should be a few times
        the image measuring precision (default 0.03 mm ≈ 2.5 pixels of a 6 mm / 512 chip).
    sigma0_max_mm : float
        Largest accepted a-posteriori standard deviation of an intersection, image mm
        (the thesis' 0.010, §4.3.2).
    max_candidates : int
        Refuse scenes whose gated combinations exceed this number (a sign of far too many
        spurious detections or of a gate far too wide).
    volume_centre_mm : (3,) tuple of float, optional
        Centre of the region where targets can be (e.g. the isocentre), object mm.
    volume_radius_mm : float, optional
        Radius of that region, mm: intersections outside it are not candidates, which removes
        many accidental two-ray matches with spurious detections.  Both or neither must be given.
    """

    epipolar_gate_mm: float = 0.03
    sigma0_max_mm: float = 0.010
    max_candidates: int = 50_000
    volume_centre_mm: tuple[float, float, float] | None = None
    volume_radius_mm: float | None = None

    def __post_init__(self) -> None:
        for name in ("epipolar_gate_mm", "sigma0_max_mm"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise InputError(f"must be a positive distance in mm, got {value}", field=name)
        if self.max_candidates < 1:
            raise InputError(f"must be ≥ 1, got {self.max_candidates}", field="max_candidates")
        if (self.volume_centre_mm is None) != (self.volume_radius_mm is None):
            raise InputError(
                "give both volume_centre_mm and volume_radius_mm, or neither",
                field="volume_radius_mm",
            )
        if self.volume_centre_mm is not None:
            centre = as_array(self.volume_centre_mm, (3,), "volume_centre_mm")
            object.__setattr__(self, "volume_centre_mm", tuple(float(v) for v in centre))
            r = self.volume_radius_mm
            if r is None or not np.isfinite(r) or r <= 0:
                raise InputError(
                    f"must be a positive distance in mm, got {r}", field="volume_radius_mm"
                )


@dataclass(frozen=True)
class MatchedPoint:
    """One target found in several images and intersected.

    Attributes
    ----------
    xyz : (3,) ndarray of float64
        Object coordinates, mm.
    sigma0_mm : float
        A-posteriori standard deviation of unit weight of its intersection, image mm.
    detections : tuple of (int or None)
        Per camera, the index of the detection used, or ``None`` where it was not seen.
    """

    xyz: FloatArray
    sigma0_mm: float
    detections: tuple[int | None, ...]

    @property
    def rays(self) -> int:
        """Number of cameras that saw the point."""
        return sum(d is not None for d in self.detections)


class AmbiguityKind(enum.Enum):
    """Why the matcher did or could not decide between combinations."""

    #: Detections that could pair with more than one partner using two rays: none is matched.
    TWO_RAY = "two-ray"
    #: A rejected combination of ≥ 3 rays that also met the σ̂0 limit but shared a detection with
    #: a better one (targets nearly on one ray or a doubled detection); the better one was kept.
    COMPETING = "competing"


@dataclass(frozen=True)
class Ambiguity:
    """A group of detections the matcher could not assign with certainty.

    Attributes
    ----------
    kind : AmbiguityKind
    detections : tuple of (camera, detection) pairs
        The detections involved, sorted.
    """

    kind: AmbiguityKind
    detections: tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class MatchResult:
    """Targets matched across the images.

    Attributes
    ----------
    points : tuple of MatchedPoint
        Matched and intersected targets, sorted by number of rays (descending), then ``σ̂0``.
    unmatched : tuple of tuple of int
        Per camera, the detections that are in no point (spurious detections, targets seen once,
        ambiguous ones).
    ambiguities : tuple of Ambiguity
        Unresolved two-ray groups and resolved competitions, for the operator.
    """

    points: tuple[MatchedPoint, ...]
    unmatched: tuple[tuple[int, ...], ...]
    ambiguities: tuple[Ambiguity, ...]

    @property
    def xyz(self) -> FloatArray:
        """``(K, 3)`` object coordinates of the matched points, mm."""
        return np.array([p.xyz for p in self.points]).reshape(-1, 3)

    @property
    def sigma0_mm(self) -> FloatArray:
        """``(K,)`` a-posteriori standard deviations, image mm."""
        return np.array([p.sigma0_mm for p in self.points])

    @property
    def unresolved(self) -> tuple[Ambiguity, ...]:
        """The two-ray ambiguities (detections left unmatched because of them)."""
        return tuple(a for a in self.ambiguities if a.kind is AmbiguityKind.TWO_RAY)


@dataclass(frozen=True)
class _Candidate:
    members: tuple[tuple[int, int], ...]  # (camera, detection), cameras ascending
    xyz: FloatArray
    sigma0: float


def match_targets(
    cameras: Sequence[ProjectiveCamera],
    image_mm: Sequence[ArrayLike],
    settings: MatchSettings | None = None,
) -> MatchResult:
    """Find which detections in the images belong to the same target and intersect them (§4.3.2).

    Parameters
    ----------
    cameras : sequence of ProjectiveCamera, length k ≥ 2
        The calibrated cameras.
    image_mm : sequence of (N_i, 2) array_like, length k
        Detected target centres per camera, observed image mm (any order, no names).
    settings : MatchSettings, optional
        Gate and limits; defaults to :class:`MatchSettings()`.

    Returns
    -------
    MatchResult
        The matched 3-D points with ``σ̂0``, rays and detection indices, the unmatched detections
        and the ambiguities.  Targets seen in fewer than two images cannot be matched.

    Raises
    ------
    InputError
        With fewer than two cameras, a length mismatch, or more gated combinations than
        ``settings.max_candidates``.
    DegenerateGeometry
        When two cameras share a perspective centre (no epipolar geometry).
    """
    cfg = settings if settings is not None else MatchSettings()
    k = len(cameras)
    if k < 2:
        raise InputError(f"matching needs at least two cameras, got {k}", field="cameras")
    if len(image_mm) != k:
        raise InputError(f"{len(image_mm)} detection sets for {k} cameras", field="image_mm")
    P = np.array([np.asarray(c.projection_matrix, dtype=np.float64) for c in cameras])
    observed, ideal = [], []
    for i, (cam, obs) in enumerate(zip(cameras, image_mm, strict=True)):
        xy = as_array(obs, (None, 2), f"image_mm[{i}]")
        observed.append(xy)
        ideal.append(cam.undistort(xy) if len(xy) else xy.reshape(0, 2))
    counts = [len(x) for x in ideal]

    gated = _gate(P, ideal, cfg.epipolar_gate_mm)
    groups = _combinations(counts, gated, cfg.max_candidates)
    candidates = _score(cameras, P, observed, groups)
    if cfg.volume_centre_mm is not None and cfg.volume_radius_mm is not None:
        centre = np.array(cfg.volume_centre_mm)
        radius = cfg.volume_radius_mm
        candidates = [c for c in candidates if np.linalg.norm(c.xyz - centre) <= radius]

    used: set[tuple[int, int]] = set()
    points: list[_Candidate] = []
    ambiguities: list[Ambiguity] = []

    # Phase 1: three or more rays, greedily by (rays ↓, σ̂0 ↑), each detection once (§4.3.2).
    multi = sorted(
        (c for c in candidates if len(c.members) >= 3), key=lambda c: (-len(c.members), c.sigma0)
    )
    for cand in multi:
        if cand.sigma0 > cfg.sigma0_max_mm:
            continue
        if used.isdisjoint(cand.members):
            points.append(cand)
            used.update(cand.members)
        elif any(_competes(cand, p) for p in points):
            ambiguities.append(Ambiguity(AmbiguityKind.COMPETING, tuple(sorted(cand.members))))

    # Phase 2: two rays among the remaining detections, only when unambiguous.
    pairs = [c for c in candidates if len(c.members) == 2 and used.isdisjoint(c.members)]
    degree: dict[tuple[int, int], int] = {}
    for c in pairs:
        for m in c.members:
            degree[m] = degree.get(m, 0) + 1
    ambiguous_edges = []
    for c in pairs:
        if all(degree[m] == 1 for m in c.members):
            if c.sigma0 <= cfg.sigma0_max_mm:
                points.append(c)
                used.update(c.members)
        else:
            ambiguous_edges.append(c.members)
    ambiguities.extend(
        Ambiguity(AmbiguityKind.TWO_RAY, group) for group in _components(ambiguous_edges)
    )

    points.sort(key=lambda c: (-len(c.members), c.sigma0))
    matched = tuple(
        MatchedPoint(
            xyz=_readonly(c.xyz),
            sigma0_mm=float(c.sigma0),
            detections=tuple(dict(c.members).get(i) for i in range(k)),
        )
        for c in points
    )
    unmatched = tuple(tuple(d for d in range(counts[i]) if (i, d) not in used) for i in range(k))
    return MatchResult(matched, unmatched, tuple(ambiguities))


def _readonly(a: FloatArray) -> FloatArray:
    out = np.array(a, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


def _competes(cand: _Candidate, kept: _Candidate) -> bool:
    """A rejected candidate competes with a kept point if it shares detections with it without
    being one of its own subsets (with four cameras a kept point's three-ray subsets also pass).
    """
    mine = set(cand.members)
    return not mine.isdisjoint(kept.members) and not mine <= set(kept.members)


def _gate(P: FloatArray, ideal: list[FloatArray], gate: float) -> dict[tuple[int, int], np.ndarray]:
    """Boolean ``(N_i, N_j)`` matrices of epipolar-gated pairs for every camera pair ``i < j``.

    A pair passes if each point lies within ``gate`` of the other's epipolar line (both one-sided
    distances), so the test is symmetric in the two images.
    """
    out: dict[tuple[int, int], np.ndarray] = {}
    for i, j in itertools.combinations(range(len(P)), 2):
        if len(ideal[i]) == 0 or len(ideal[j]) == 0:
            out[(i, j)] = np.zeros((len(ideal[i]), len(ideal[j])), dtype=bool)
            continue
        F = fundamental_matrix(P[i], P[j])
        d_in_j = epipolar_distance(F, ideal[i], ideal[j])
        d_in_i = epipolar_distance(F.T, ideal[j], ideal[i]).T
        out[(i, j)] = np.maximum(d_in_j, d_in_i) <= gate
    return out


def _combinations(
    counts: list[int], gated: dict[tuple[int, int], np.ndarray], limit: int
) -> list[tuple[tuple[int, int], ...]]:
    """All sets of ≥ 2 detections, at most one per camera, that are pairwise gated (cliques)."""
    k = len(counts)
    out: list[tuple[tuple[int, int], ...]] = []

    def extend(members: tuple[tuple[int, int], ...], allowed: list[np.ndarray]) -> None:
        last = members[-1][0]
        for cam in range(last + 1, k):
            for det in np.flatnonzero(allowed[cam]):
                grown = (*members, (cam, int(det)))
                out.append(grown)
                if len(out) > limit:
                    raise InputError(
                        f"more than {limit} gated target combinations: too many spurious "
                        "detections or an epipolar gate far too wide",
                        field="image_mm",
                    )
                narrowed = [
                    allowed[c] & gated[(cam, c)][det] if c > cam else allowed[c] for c in range(k)
                ]
                extend(grown, narrowed)

    for cam in range(k):
        for det in range(counts[cam]):
            allowed = [
                gated[(cam, c)][det] if c > cam else np.zeros(counts[c], dtype=bool)
                for c in range(k)
            ]
            extend(((cam, det),), allowed)
    return out


def _score(
    cameras: Sequence[ProjectiveCamera],
    P: FloatArray,
    observed: list[FloatArray],
    groups: list[tuple[tuple[int, int], ...]],
) -> list[_Candidate]:
    """Intersect every combination in one batch (§2.3) and drop points behind a camera."""
    if not groups:
        return []
    obs = np.full((len(cameras), len(groups), 2), np.nan)
    for n, g in enumerate(groups):
        for c, d in g:
            obs[c, n] = observed[c][d]
    batch = intersect(cameras, obs)
    ok = batch.intersected.copy()
    for c in range(len(cameras)):
        mine = ok & ~np.isnan(obs[c, :, 0])
        ok[mine] = in_front(P[c], batch.points[mine])
    return [
        _Candidate(g, batch.points[n], float(batch.sigma0[n]))
        for n, g in enumerate(groups)
        if ok[n]
    ]


def _components(
    edges: list[tuple[tuple[int, int], ...]],
) -> list[tuple[tuple[int, int], ...]]:
    """Connected groups of detections joined by the ambiguous two-ray candidates."""
    parent: dict[tuple[int, int], tuple[int, int]] = {}

    def find(a: tuple[int, int]) -> tuple[int, int]:
        while parent.setdefault(a, a) != a:
            a = parent[a]
        return a

    for a, b in edges:
        parent[find(a)] = find(b)
    groups: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for node in parent:
        groups.setdefault(find(node), []).append(node)
    return sorted(tuple(sorted(g)) for g in groups.values())
