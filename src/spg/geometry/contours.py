"""Where a ray leaves a body outlined by a stack of axial contours (the beam's entry point).

A structure set outlines the body (the EXTERNAL region of interest) by closed planar polygons on
the CT's axial planes (constant z).  SPG models the body as each plane's polygons extruded over
its slab: from halfway to the plane below to halfway to the plane above (the outermost planes
extend by half their neighbour's spacing).  A point is inside when it lies, by the even-odd rule
(holes are polygons inside polygons), within the polygons of its slab.

:func:`ray_exit` follows the ray ``o + s·u`` (``s ≥ 0``) and returns the largest ``s`` at which
it is still inside: for the ray from the isocentre towards the source, the point where the beam's
central axis enters the skin.  The candidates are exact — the crossings of the ray with every
polygon edge (extruded) and with every slab face — so no step size is involved.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from spg.errors import DegenerateGeometry
from spg.geometry.validate import FloatArray, as_array

__all__ = ["ray_exit"]

_Z_TOL_MM = 1e-3


def _levels(contours: Sequence[FloatArray]) -> tuple[FloatArray, list[list[FloatArray]]]:
    """Distinct plane heights (sorted) and the 2-D polygons on each."""
    zs: list[float] = []
    polys: list[list[FloatArray]] = []
    for c in sorted(contours, key=lambda c: float(c[0, 2])):
        z = float(c[0, 2])
        if zs and abs(z - zs[-1]) <= _Z_TOL_MM:
            polys[-1].append(c[:, :2])
        else:
            zs.append(z)
            polys.append([c[:, :2]])
    return np.array(zs), polys


def _inside(xy: FloatArray, polygons: list[FloatArray]) -> bool:
    """Even-odd point-in-polygon over all ``polygons`` of one plane."""
    x, y = float(xy[0]), float(xy[1])
    count = 0
    for p in polygons:
        a, b = p, np.roll(p, -1, axis=0)
        crosses = (a[:, 1] > y) != (b[:, 1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        count += int(np.count_nonzero(crosses & (x < xc)))
    return count % 2 == 1


def _edge_crossings(
    o: FloatArray, u: FloatArray, polygons: list[FloatArray], s0: float, s1: float
) -> list[float]:
    """Ray parameters in ``[s0, s1]`` where the ray's x-y track crosses a polygon edge."""
    out: list[float] = []
    d = u[:2]
    for p in polygons:
        a, b = p, np.roll(p, -1, axis=0)
        e = b - a
        denom = d[0] * e[:, 1] - d[1] * e[:, 0]
        ok = np.abs(denom) > 1e-12
        w = a - o[:2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / denom
            r = (w[:, 0] * d[1] - w[:, 1] * d[0]) / denom
        hit = ok & (r >= 0.0) & (r <= 1.0) & (s >= s0) & (s <= s1)
        out.extend(float(v) for v in s[hit])
    return out


def ray_exit(
    origin: FloatArray, direction: FloatArray, contours: Sequence[FloatArray]
) -> float | None:
    """The largest ray parameter at which ``origin + s·direction`` is inside the body.

    Parameters
    ----------
    origin : (3,) array_like
        Ray origin (the isocentre), mm, in the contours' frame.
    direction : (3,) array_like
        Unit direction (towards the source).
    contours : sequence of (N, 3) array_like
        Closed planar polygons, each at constant z (N ≥ 3, mm).

    Returns
    -------
    float or None
        ``s`` in mm (the entry point is ``origin + s·direction``); None when the ray never is
        inside the body.

    Raises
    ------
    DegenerateGeometry
        No contours.
    """
    o = as_array(origin, (3,), "origin")
    u = as_array(direction, (3,), "direction")
    u = u / np.linalg.norm(u)
    polys = [as_array(c, (None, 3), "contour") for c in contours]
    if not polys:
        raise DegenerateGeometry("no contours outline the body")
    zs, planes = _levels(polys)
    gaps = np.diff(zs)
    lower = np.concatenate([[zs[0] - (gaps[0] / 2 if gaps.size else 0.0)], zs[1:] - gaps / 2])
    upper = np.concatenate([zs[:-1] + gaps / 2, [zs[-1] + (gaps[-1] / 2 if gaps.size else 0.0)]])
    reach = max(float(np.max(np.linalg.norm(p - o, axis=1))) for p in polys) + 1.0
    candidates: list[float] = [0.0, reach]
    spans: list[tuple[float, float, int]] = []
    for k in range(zs.size):
        if abs(u[2]) < 1e-12:
            if not (lower[k] - _Z_TOL_MM <= o[2] <= upper[k] + _Z_TOL_MM):
                continue
            s0, s1 = 0.0, reach
        else:
            a, b = (lower[k] - o[2]) / u[2], (upper[k] - o[2]) / u[2]
            s0, s1 = max(min(a, b), 0.0), min(max(a, b), reach)
            if s0 >= s1:
                continue
        spans.append((s0, s1, k))
        candidates += [s0, s1, *_edge_crossings(o, u, planes[k], s0, s1)]
    if not spans:
        return None
    cuts = np.unique(np.array(candidates))
    best: float | None = None
    for s_a, s_b in itertools.pairwise(cuts):
        m = 0.5 * (s_a + s_b)
        for s0, s1, k in spans:
            if s0 <= m <= s1:
                if _inside((o + m * u)[:2], planes[k]):
                    best = float(s_b)
                break
    return best
