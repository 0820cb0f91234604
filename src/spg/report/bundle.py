"""The bundle adjustment's result as the ``spg bundle --json`` object and as a text report.

Lengths in mm, angles in degrees (radians inside :class:`~spg.geometry.bundle.result.BundleResult`).
"""

from __future__ import annotations

import math
from typing import Any

from spg.formats.points import point_json
from spg.geometry.bundle.result import BundleResult
from spg.geometry.camera import Exterior

__all__ = ["format_report", "result_to_json"]

_ANGLES = ("omega", "kappa", "phi")


def _deg(x: float) -> float:
    return math.degrees(x)


def _image_values(e: Exterior) -> dict[str, float]:
    return {
        "omega": _deg(e.omega),
        "kappa": _deg(e.kappa),
        "phi": _deg(e.phi),
        "Xc": e.Xc,
        "Yc": e.Yc,
        "Zc": e.Zc,
    }


def result_to_json(result: BundleResult) -> dict[str, Any]:
    """The ``spg bundle --json`` object (keys of issue 3 plus diagnostics).

    Lengths in mm, angles in degrees.  ``points`` and ``images`` hold exactly the issue's keys;
    ellipsoids, correlations and the standardized residuals are separate top-level keys.
    """
    problem = result.problem
    obs = problem.observations
    cameras: dict[str, Any] = {}
    for cam in result.cameras:
        entry: dict[str, Any] = dict(cam.values)
        entry["distortion"] = cam.model.value
        entry["affinity"] = cam.affinity
        entry["std"] = dict(cam.std)
        cameras[cam.name] = entry
    images: dict[str, Any] = {}
    correlations: dict[str, Any] = {}
    for im in result.images:
        img_entry: dict[str, Any] = dict(_image_values(im.exterior))
        img_entry["std"] = {n: (_deg(s) if n in _ANGLES else s) for n, s in im.std.items()}
        images[im.name] = img_entry
        correlations[im.name] = {
            "names": list(im.correlation_names),
            "matrix": im.correlation,
        }
    pts = result.points
    points = {n: point_json(pts.xyz[i], pts.std[i]) for i, n in enumerate(pts.names)}
    ellipsoids = {
        n: {"axes": pts.axes[i], "directions": pts.directions[i].T}
        for i, n in enumerate(pts.names)
        if pts.rays[i] > 0
    }
    img_names = [im.name for im in problem.images]
    residuals = []
    standardized = []
    for k in range(len(obs)):
        im, pt = img_names[obs.image[k]], pts.names[obs.point[k]]
        residuals.append(
            {"image": im, "point": pt, "vx": result.residuals[k, 0], "vy": result.residuals[k, 1]}
        )
        standardized.append(
            {
                "image": im,
                "point": pt,
                "wx": result.standardized[k, 0],
                "wy": result.standardized[k, 1],
                "rx": result.redundancy[k, 0],
                "ry": result.redundancy[k, 1],
            }
        )
    return {
        "converged": result.converged,
        "reason": result.reason,
        "sigma0": result.sigma0,
        "sigma0_apriori": result.sigma0_apriori,
        "dof": result.dof,
        "iterations": result.iterations,
        "condition": result.condition,
        "points": points,
        "images": images,
        "cameras": cameras,
        "residuals": residuals,
        "suspects": [
            {"image": s.image, "point": s.point, "coordinate": s.coordinate, "w": s.w, "v": s.v}
            for s in result.suspects
        ],
        "snooping": {
            "test": result.test,
            "critical": result.critical,
            "standardized": standardized,
        },
        "ellipsoids": ellipsoids,
        "correlations": correlations,
    }


def _fmt(v: float, width: int = 12, digits: int = 4) -> str:
    if not math.isfinite(v):
        return f"{'-':>{width}}"
    return f"{v:{width}.{digits}f}"


def _sci(v: float, width: int = 12) -> str:
    if not math.isfinite(v):
        return f"{'-':>{width}}"
    return f"{v:{width}.4e}"


def format_report(result: BundleResult, title: str = "BUNDLE ADJUSTMENT") -> str:
    """A plain-text report in the manner of the thesis' Appendix A.

    Parameters
    ----------
    result : BundleResult
    title : str, optional

    Returns
    -------
    str
        Summary, interior and exterior orientation with standard deviations and per-image
        correlation matrices, object points with standard deviations and ellipsoid axes,
        residuals with standardized residuals, and the data-snooping suspects.
    """
    p = result.problem
    pts = result.points
    n_obs = len(p.observations)
    lines = [
        title,
        "=" * len(title),
        f"images {len(p.images)}   cameras {len(p.cameras)}   points {len(pts)} "
        f"(control coordinates {int(pts.fixed.sum())})   observations {n_obs} "
        f"({2 * n_obs} image coordinates)",
        f"iterations {result.iterations}   converged {'yes' if result.converged else 'NO'} "
        f"({result.reason})",
        f"degrees of freedom {result.dof}   sigma0 a posteriori {result.sigma0:.6g} mm   "
        f"a priori {result.sigma0_apriori:.6g} mm   ratio "
        f"{result.sigma0 / result.sigma0_apriori:.4f}",
        f"condition number of the reduced normals {result.condition:.3g}",
        "",
    ]
    for cam in result.cameras:
        lines.append(
            f"CAMERA {cam.name}   additional parameters: {cam.model.value}"
            f"{' + affinity' if cam.affinity else ''}"
        )
        lines.append(f"  {'parameter':<10}{'value':>16}{'std':>14}")
        for n, v in cam.values.items():
            s = cam.std[n]
            std = "fixed" if n not in cam.free else _sci(s, 14).strip()
            lines.append(f"  {n:<10}{v:>16.8g}{std:>14}")
        lines.append("")
    for im in result.images:
        e = im.exterior
        lines.append(f"IMAGE {im.name}   camera {im.camera}   {im.observations} points")
        for n, v in _image_values(e).items():
            s = im.std[n]
            unit = "deg" if n in _ANGLES else "mm"
            s_txt = "fixed" if s == 0.0 else f"{(_deg(s) if n in _ANGLES else s):.6g}"
            lines.append(f"  {n:<6}{v:>16.6f} {unit:<4} std {s_txt}")
        if im.correlation_names:
            lines.append("  correlation matrix")
            lines.append("        " + "".join(f"{n:>8}" for n in im.correlation_names))
            for n, row in zip(im.correlation_names, im.correlation, strict=True):
                lines.append(f"  {n:<6}" + "".join(_fmt(c, 8, 3) for c in row))
        lines.append("")
    lines.append("OBJECT POINTS (mm)")
    lines.append(
        f"  {'point':<10}{'X':>12}{'Y':>12}{'Z':>12}{'sX':>9}{'sY':>9}{'sZ':>9}"
        f"{'rays':>6}   ellipsoid semi-axes"
    )
    for i, n in enumerate(pts.names):
        flag = "".join("XYZ"[k] if pts.fixed[i, k] else "" for k in range(3))
        axes = " ".join(_fmt(a, 7, 4) for a in pts.axes[i])
        lines.append(
            f"  {n:<10}"
            + "".join(_fmt(v, 12, 4) for v in pts.xyz[i])
            + "".join(_fmt(v, 9, 4) for v in pts.std[i])
            + f"{pts.rays[i]:>6}   {axes}"
            + (f"   control {flag}" if flag else "")
        )
    lines.append("")
    lines.append("RESIDUALS (image mm) AND STANDARDIZED RESIDUALS")
    lines.append(f"  {'image':<10}{'point':<10}{'vx':>12}{'vy':>12}{'wx':>8}{'wy':>8}")
    obs = p.observations
    for k in range(n_obs):
        lines.append(
            f"  {p.images[obs.image[k]].name:<10}{pts.names[obs.point[k]]:<10}"
            + _fmt(result.residuals[k, 0], 12, 6)
            + _fmt(result.residuals[k, 1], 12, 6)
            + _fmt(result.standardized[k, 0], 8, 2)
            + _fmt(result.standardized[k, 1], 8, 2)
        )
    lines.append("")
    lines.append(f"DATA SNOOPING: {result.test}")
    if result.suspects:
        for sus in result.suspects:
            lines.append(
                f"  suspect: image {sus.image} point {sus.point} {sus.coordinate}  w {sus.w:.2f}"
            )
    else:
        lines.append("  no suspects")
    return "\n".join(lines) + "\n"
