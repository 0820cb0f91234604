"""Naming intersected targets by their pattern of inter-target distances (beyond §8.4.1).

In the thesis the reference targets on the patient's head are named by the operator (§8.4.1, §9.6
(iii)); a misidentification shows only as a failed or poor transformation (§8.4.2).  Here the 3-D
points found by :func:`spg.identify.matching.match_targets` are named automatically: distances
are invariant under the rigid motion between the scan and the beam system (and change only by the
small scale difference between CT and photogrammetry), so the correspondence between the points
and the plan's reference targets is the one under which the two distance matrices agree.

Algorithm
---------
1. **Interpretation tree** (:mod:`spg.identify.interpretation`).  Each measured point is given
   a plan target or none, depth first.  A pair of assignments ``p→a, q→b`` is compatible when
   ``|d(p, q) − d(a, b)| ≤ distance_tolerance_mm + scale_tolerance · d(a, b)``; forward checking
   keeps, for every point still to decide, only the targets compatible with all assignments so far,
   and a branch is cut when it can no longer reach the largest number of matches found.  Some plan
   targets may be hidden and some points may be spurious: both simply stay unassigned.
2. **Similarity confirmation.**  Each complete interpretation is fitted by the similarity transform
   of Eq. 8.1 (closed form, proper rotation: Umeyama 1991, doi:10.1109/34.88573) and kept only if
   its largest residual and its scale are within limits.  The fit, not the distance matrix alone,
   ranks the interpretations: distances cannot tell a pattern from its mirror image, and targets on
   a head are often placed nearly mirror-symmetrically (two temples, two cheek bones); only a
   proper rotation can.
3. **Ambiguity.**  The interpretation with most matches and the smallest RMS residual wins — unless
   another interpretation with as many matches fits nearly as well (a symmetric pattern).  That is
   reported as a failure with both explanations, never resolved by a silent guess.

:func:`check_naming` runs step 2 alone on a naming given by the operator, so a misidentification
is caught by the residuals as §8.4.2 requires.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from spg.errors import DegenerateGeometry, InputError
from spg.geometry.similarity import Similarity, TransformView, similarity_closed_form
from spg.geometry.validate import FloatArray, as_array
from spg.identify.interpretation import InterpretationTree, Pairs, TreeTooLarge

__all__ = [
    "NamingFit",
    "PatternMatch",
    "PatternSettings",
    "check_naming",
    "name_by_pattern",
]


@dataclass(frozen=True)
class PatternSettings:
    """Tolerances of the pattern naming.

    Parameters
    ----------
    distance_tolerance_mm : float
        Allowed difference of a measured and a plan distance, mm (≈ 3·√2 × the plan's coordinate
        noise; the default suits 0.3–1 mm).
    scale_tolerance : float
        Allowed relative scale difference between scan and beam system (0.02 = 2 %); it widens the
        distance tolerance by ``scale_tolerance · distance`` and bounds the fitted scale.
    max_residual_mm : float
        Largest accepted residual (vector length) of a target in the similarity fit, mm.
    min_matches : int
        Fewest matched targets for a naming (≥ 3; the default 4 leaves redundancy to detect a
        wrong interpretation).
    ambiguity_ratio, ambiguity_gap_mm : float
        The runner-up interpretation (as many matches, different names) makes the result ambiguous
        unless its RMS residual is both ≥ ``ambiguity_ratio`` × and ≥ ``ambiguity_gap_mm`` more
        than the best one's.
    max_nodes : int
        Give up (``ok=False``) after visiting this many nodes of the interpretation tree.
    """

    distance_tolerance_mm: float = 4.0
    scale_tolerance: float = 0.02
    max_residual_mm: float = 4.0
    min_matches: int = 4
    ambiguity_ratio: float = 2.0
    ambiguity_gap_mm: float = 0.5
    max_nodes: int = 200_000

    def __post_init__(self) -> None:
        for name in ("distance_tolerance_mm", "max_residual_mm"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise InputError(f"must be a positive distance in mm, got {value}", field=name)
        if not 0 <= self.scale_tolerance < 0.5:
            raise InputError(
                f"must be in [0, 0.5), got {self.scale_tolerance}", field="scale_tolerance"
            )
        if self.min_matches < 3:
            raise InputError(
                f"a similarity needs ≥ 3 targets, got {self.min_matches}", field="min_matches"
            )
        if not self.ambiguity_ratio >= 1 or not self.ambiguity_gap_mm >= 0:
            raise InputError(
                "ambiguity_ratio must be ≥ 1 and ambiguity_gap_mm ≥ 0", field="ambiguity_ratio"
            )
        if self.max_nodes < 1:
            raise InputError(f"must be ≥ 1, got {self.max_nodes}", field="max_nodes")


@dataclass(frozen=True)
class NamingFit(TransformView):
    """The closed-form ``beam_from_scan`` of one naming and its targets' residuals (Eq. 8.1).

    A thin view, not a second fit: the transform is
    :func:`spg.geometry.similarity.similarity_closed_form` (one SVD, Umeyama 1991) and this type
    only keeps the residuals the pattern search ranks namings by, in the naming's order.  The
    full least-squares adjustment with standard deviations and data snooping is
    :func:`spg.geometry.similarity_fit.fit_similarity`; positioning runs it on the names found
    here.

    Attributes
    ----------
    transform : Similarity
        ``X_beam = t + s·R·X_scan``, frames ``scan`` → ``beam``.
    residuals_mm : (K, 3) ndarray
        ``X_beam − (t + s·R·X_scan)`` per matched target, mm.
    """

    transform: Similarity
    residuals_mm: FloatArray

    @classmethod
    def of(cls, scan_mm: ArrayLike, beam_mm: ArrayLike) -> NamingFit:
        """Fit ``beam ≈ t + s·R·scan`` in closed form (Eq. 8.1-8.2) and keep the residuals.

        Parameters
        ----------
        scan_mm, beam_mm : (K, 3) array_like
            Corresponding points, K ≥ 3, mm.

        Returns
        -------
        NamingFit

        Raises
        ------
        InputError
            With fewer than three points or different lengths.
        DegenerateGeometry
            When the scan points are (nearly) collinear: the rotation about their line is
            undetermined.
        """
        A = as_array(scan_mm, (None, 3), "scan_mm")
        B = as_array(beam_mm, (None, 3), "beam_mm")
        if len(A) != len(B):
            raise InputError(f"{len(A)} scan points for {len(B)} beam points", field="beam_mm")
        if len(A) < 3:
            raise InputError(f"a similarity needs ≥ 3 points, got {len(A)}", field="scan_mm")
        transform = similarity_closed_form(A, B, source="scan", target="beam")
        residuals = B - transform.apply(A)
        residuals.setflags(write=False)
        return cls(transform, residuals)

    @property
    def rms_mm(self) -> float:
        """RMS of the residual vector lengths, mm."""
        return float(np.sqrt(np.mean(np.sum(self.residuals_mm**2, axis=1))))

    @property
    def max_residual_mm(self) -> float:
        """Largest residual vector length, mm."""
        return float(np.max(np.linalg.norm(self.residuals_mm, axis=1)))

    @property
    def sigma0_mm(self) -> float:
        """A-posteriori standard deviation of a coordinate, ``sqrt(vᵀv / (3K − 7))``, mm."""
        dof = 3 * len(self.residuals_mm) - 7
        return float(np.sqrt(np.sum(self.residuals_mm**2) / dof)) if dof > 0 else float("nan")

    def reordered(self, order: Sequence[int]) -> NamingFit:
        """The same transform with the residuals in ``order``."""
        residuals = self.residuals_mm[list(order)]
        residuals.setflags(write=False)
        return NamingFit(self.transform, residuals)


@dataclass(frozen=True)
class PatternMatch:
    """The naming of measured points after the plan's reference targets.

    Attributes
    ----------
    ok : bool
        True when the naming is unique and confirmed by the similarity fit.
    reason : str
        Why not, when ``ok`` is False (empty otherwise).
    pairs : tuple of (int, str)
        ``(point index, target id)`` of the best interpretation, by point index (empty if none).
    unmatched_points : tuple of int
        Measured points without a name (spurious or not in the plan).
    missing_targets : tuple of str
        Plan targets without a point (hidden), in plan order.
    fit : NamingFit or None
        ``beam_from_scan`` of the best interpretation, with residuals in ``pairs`` order.
    distance_rms_mm : float
        RMS of ``d_beam − s·d_scan`` over the matched pairs of targets, mm (NaN if no fit).
    alternative : tuple of (int, str) or None
        The runner-up interpretation with as many matches, if any.
    alternative_rms_mm : float
        Its RMS residual, mm (inf if none).
    """

    ok: bool
    reason: str
    pairs: tuple[tuple[int, str], ...]
    unmatched_points: tuple[int, ...]
    missing_targets: tuple[str, ...]
    fit: NamingFit | None
    distance_rms_mm: float
    alternative: tuple[tuple[int, str], ...] | None = None
    alternative_rms_mm: float = float("inf")

    def names(self) -> dict[int, str]:
        """``{point index: target id}``."""
        return dict(self.pairs)

    def checked(self) -> PatternMatch:
        """Return ``self`` if ``ok``, else raise.

        Raises
        ------
        DegenerateGeometry
            With :attr:`reason`: the pattern does not determine the names uniquely or at all.
        """
        if not self.ok:
            raise DegenerateGeometry(f"target naming failed: {self.reason}")
        return self


def _plan(plan_ids: Sequence[str], plan_scan_mm: ArrayLike) -> tuple[tuple[str, ...], FloatArray]:
    ids = tuple(plan_ids)
    X = as_array(plan_scan_mm, (None, 3), "plan_scan_mm")
    if len(ids) != len(X):
        raise InputError(f"{len(ids)} ids for {len(X)} plan targets", field="plan_ids")
    for i in ids:
        if not isinstance(i, str) or not i:
            raise InputError(f"target ids must be non-empty strings, got {i!r}", field="plan_ids")
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise InputError(f"duplicate target id {', '.join(dup)}", field="plan_ids")
    return ids, X


def _distances(X: FloatArray) -> FloatArray:
    return np.linalg.norm(X[:, None, :] - X[None, :, :], axis=2)


def _evaluate(
    pairs: Sequence[tuple[int, int]],
    points: FloatArray,
    plan: FloatArray,
    cfg: PatternSettings,
    names: Sequence[str] | None = None,
) -> tuple[NamingFit | None, str]:
    """Fit an interpretation: the fit and ``""`` if acceptable, else the fit (or None) and why.

    ``names`` (the target of each pair) lets the reason name the worst-fitting target.
    """
    rows = [p for p, _ in pairs]
    cols = [a for _, a in pairs]
    try:
        fit = NamingFit.of(plan[cols], points[rows])
    except DegenerateGeometry as exc:
        return None, str(exc)
    problems = []
    if abs(fit.scale - 1.0) > cfg.scale_tolerance:
        problems.append(
            f"scale {fit.scale:.4f} differs from 1 by more than {cfg.scale_tolerance:g}"
        )
    if fit.max_residual_mm > cfg.max_residual_mm:
        text = f"largest residual {fit.max_residual_mm:.2f} mm exceeds {cfg.max_residual_mm:g} mm"
        if names is not None:
            worst = int(np.argmax(np.linalg.norm(fit.residuals_mm, axis=1)))
            text += f" at target {names[worst]} (point {rows[worst]})"
        problems.append(text)
    return fit, "; ".join(problems)


def _distance_rms(
    pairs: Sequence[tuple[int, int]], points: FloatArray, plan: FloatArray, scale: float
) -> float:
    rows = [p for p, _ in pairs]
    cols = [a for _, a in pairs]
    d = _distances(points[rows]) - scale * _distances(plan[cols])
    iu = np.triu_indices(len(rows), 1)
    return float(np.sqrt(np.mean(d[iu] ** 2)))


def check_naming(
    points_beam_mm: ArrayLike,
    point_ids: Sequence[str],
    plan_ids: Sequence[str],
    plan_scan_mm: ArrayLike,
    settings: PatternSettings | None = None,
) -> PatternMatch:
    """Confirm a given naming of measured points by the similarity fit (§8.4.2).

    "If an incorrect target identification occurred … very poor residuals will result" (§8.4.2):
    the naming is accepted only if the fitted scale and every residual are within the limits.

    Parameters
    ----------
    points_beam_mm : (N, 3) array_like
        Measured (intersected) target coordinates in the beam system, mm.
    point_ids : sequence of str, length N
        The plan id of each measured point (e.g. the operator's naming).
    plan_ids : sequence of str, length M
        The plan's reference target ids.
    plan_scan_mm : (M, 3) array_like
        Their scan coordinates, mm.
    settings : PatternSettings, optional

    Returns
    -------
    PatternMatch
        ``ok`` with the fit, or ``ok=False`` naming the worst target.

    Raises
    ------
    InputError
        On an id not in the plan, a repeated id, a length mismatch or fewer than
        ``settings.min_matches`` points.
    """
    cfg = settings if settings is not None else PatternSettings()
    points = as_array(points_beam_mm, (None, 3), "points_beam_mm")
    ids, plan = _plan(plan_ids, plan_scan_mm)
    names = tuple(point_ids)
    if len(names) != len(points):
        raise InputError(f"{len(names)} ids for {len(points)} points", field="point_ids")
    unknown = [n for n in names if n not in ids]
    if unknown:
        raise InputError(f"not in the plan: {', '.join(map(str, unknown))}", field="point_ids")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"named twice: {', '.join(dup)}", field="point_ids")
    if len(names) < cfg.min_matches:
        raise InputError(
            f"{len(names)} named points; at least {cfg.min_matches} are needed",
            field="point_ids",
        )
    pairs = [(p, ids.index(n)) for p, n in enumerate(names)]
    fit, reason = _evaluate(pairs, points, plan, cfg, names)
    if reason:
        reason += ": a misidentification?"
    return _result(pairs, ids, points, plan, fit, reason)


def _result(
    pairs: Sequence[tuple[int, int]],
    ids: tuple[str, ...],
    points: FloatArray,
    plan: FloatArray,
    fit: NamingFit | None,
    reason: str,
    alternative: Sequence[tuple[int, int]] | None = None,
    alternative_rms: float = float("inf"),
) -> PatternMatch:
    order = sorted(range(len(pairs)), key=lambda n: pairs[n][0])
    pairs = [pairs[n] for n in order]
    if fit is not None:
        fit = fit.reordered(order)
    matched_points = {p for p, _ in pairs}
    matched_targets = {a for _, a in pairs}
    return PatternMatch(
        ok=not reason,
        reason=reason,
        pairs=tuple((p, ids[a]) for p, a in pairs),
        unmatched_points=tuple(p for p in range(len(points)) if p not in matched_points),
        missing_targets=tuple(ids[a] for a in range(len(ids)) if a not in matched_targets),
        fit=fit,
        distance_rms_mm=(
            _distance_rms(pairs, points, plan, fit.scale) if fit is not None else float("nan")
        ),
        alternative=(
            tuple(sorted((p, ids[a]) for p, a in alternative)) if alternative is not None else None
        ),
        alternative_rms_mm=alternative_rms,
    )


def name_by_pattern(
    points_beam_mm: ArrayLike,
    plan_ids: Sequence[str],
    plan_scan_mm: ArrayLike,
    settings: PatternSettings | None = None,
) -> PatternMatch:
    """Name measured 3-D points after the plan's reference targets by their distance pattern.

    Parameters
    ----------
    points_beam_mm : (N, 3) array_like
        Intersected target coordinates in the beam system, mm (may include spurious points).
    plan_ids : sequence of str, length M
        The plan's reference target ids.
    plan_scan_mm : (M, 3) array_like
        Their scan (CT/MRI) coordinates, mm (some may be hidden from the cameras).
    settings : PatternSettings, optional

    Returns
    -------
    PatternMatch
        ``ok`` with the names and the ``beam_from_scan`` fit; or ``ok=False`` when no
        interpretation of at least ``min_matches`` targets fits, when the pattern is ambiguous
        (best and runner-up too close: both are returned), or when the search is too large.

    Raises
    ------
    InputError
        On duplicate plan ids or mismatched lengths.
    """
    cfg = settings if settings is not None else PatternSettings()
    points = as_array(points_beam_mm, (None, 3), "points_beam_mm")
    ids, plan = _plan(plan_ids, plan_scan_mm)
    n, m = len(points), len(plan)

    def unnamed(reason: str) -> PatternMatch:
        return _result((), ids, points, plan, None, reason)

    if min(n, m) < cfg.min_matches:
        return unnamed(
            f"{n} points and {m} plan targets: at least {cfg.min_matches} of each are needed",
        )
    Dm, Dp = _distances(points), _distances(plan)
    tol = cfg.distance_tolerance_mm + cfg.scale_tolerance * Dp  # (M, M)
    compatible = np.abs(Dm[:, :, None, None] - Dp[None, None, :, :]) <= tol[None, None, :, :]
    compatible &= ~np.eye(m, dtype=bool)[None, None, :, :]

    def score(pairs: Pairs) -> tuple[float, NamingFit] | None:
        fit, reason = _evaluate(pairs, points, plan, cfg)
        return None if reason or fit is None else (fit.rms_mm, fit)

    tree = InterpretationTree(
        compatible, score, min_matches=cfg.min_matches, max_nodes=cfg.max_nodes
    )
    try:
        ranked = tree.run()
    except TreeTooLarge:
        return unnamed(
            f"the interpretation search exceeded {cfg.max_nodes} nodes: the pattern "
            "is too uniform for the tolerances",
        )
    if not ranked:
        return unnamed(
            f"no assignment of {cfg.min_matches} or more points to plan targets fits "
            f"the plan's distances within {cfg.distance_tolerance_mm:g} mm and a "
            f"similarity within {cfg.max_residual_mm:g} mm",
        )
    best_rms, best_pairs, best_fit = ranked[0]
    if len(ranked) > 1:
        alt_rms, alt_pairs, _ = ranked[1]
        separated = (
            alt_rms >= cfg.ambiguity_ratio * best_rms and alt_rms - best_rms >= cfg.ambiguity_gap_mm
        )
        reason = (
            ""
            if separated
            else (
                f"ambiguous pattern: the best naming (RMS {best_rms:.2f} mm) and another "
                f"(RMS {alt_rms:.2f} mm) explain the points almost equally well"
            )
        )
        return _result(best_pairs, ids, points, plan, best_fit, reason, alt_pairs, alt_rms)
    return _result(best_pairs, ids, points, plan, best_fit, "")
