"""Bundle-adjustment files: the PROJECT.json reader and the result's JSON and text report.

The project format (docs/BUNDLE.md; lengths in mm, angles in degrees, image coordinates in mm)::

    {"units": "mm, degrees",
     "cameras": {"cam": {"c": -206.265, "xp": 0.0, "yp": 0.0, "fixed": ["c", "xp", "yp"],
                         "distortion": "none|brown|el-hakim", "affinity": false,
                         "k1": 0.0, …, "std": {"c": 0.01}}},
     "images": {"img1": {"camera": "cam", "omega": 198.15, "kappa": 53.53, "phi": 0.01,
                         "Xc": -10.7, "Yc": 1471.0, "Zc": 4707.7, "fixed": ["Xc", "Yc", "Zc"],
                         "std": {"omega": 0.01}}},
     "points": {"F1": {"X": 2882.0, "Y": 589.0, "Z": 2724.0, "fixed": [], "std": null}},
     "observations": [{"image": "img1", "point": "F1", "x": -7.0921, "y": 14.5730, "std": 0.001}],
     "options": {"max_iterations": 50, "threshold": 1e-8, "image_std": 0.001, "alpha": 0.001,
                 "snooping": "tau|w", "covariance": true, "max_condition": 1e12}}

Every defect — a missing or unknown key, a wrong type, a name that refers to nothing — raises
:class:`~spg.errors.InputError` naming the file and the key path (``images.img1.omega``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from spg import inputs
from spg.errors import InputError
from spg.geometry.bundle.model import EXTERIOR_NAMES, AdditionalParameters, interior_names
from spg.geometry.bundle.problem import (
    BundleCamera,
    BundleImage,
    BundleOptions,
    BundleProblem,
    ObservationSet,
    PointSet,
    SnoopingTest,
)
from spg.geometry.bundle.result import BundleResult
from spg.geometry.camera import Exterior

__all__ = [
    "format_report",
    "parse_project",
    "read_json",
    "read_project",
    "result_to_json",
]

_ANGLES = ("omega", "kappa", "phi")
_CAMERA_KEYS = {"distortion", "affinity", "fixed", "std"}
_IMAGE_KEYS = {"camera", "fixed", "std", *EXTERIOR_NAMES}
_POINT_KEYS = {"X", "Y", "Z", "fixed", "std"}
_OBS_KEYS = {"image", "point", "x", "y", "std"}
_OPTION_KEYS = {
    "max_iterations",
    "threshold",
    "image_std",
    "alpha",
    "snooping",
    "covariance",
    "max_condition",
}
_TOP_KEYS = {"units", "cameras", "images", "points", "observations", "options"}


def read_json(path: str | Path) -> Any:
    """Load a JSON file; unreadable, malformed or hostile files (the limits of :mod:`spg.inputs`)
    raise :class:`InputError`.
    """
    return inputs.read_json(path)


class _Reader:
    """Typed access to a parsed JSON object with errors naming the source and key path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, message: str) -> InputError:
        return InputError(message, source=self.source, field=key or None)

    def mapping(self, value: Any, key: str) -> Mapping[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(key, f"must be an object, got {type(value).__name__}")
        return value

    def keys(self, value: Mapping[str, Any], key: str, allowed: set[str]) -> None:
        unknown = sorted(set(value) - allowed)
        if unknown:
            raise self.fail(
                f"{key}.{unknown[0]}" if key else unknown[0],
                f"unknown key; allowed: {', '.join(sorted(allowed))}",
            )

    def number(self, value: Any, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, f"must be a number, got {json.dumps(value)}")
        if not math.isfinite(value):
            raise self.fail(key, "must be finite")
        return float(value)

    def positive(self, value: Any, key: str) -> float:
        v = self.number(value, key)
        if v <= 0:
            raise self.fail(key, f"must be positive, got {v}")
        return v

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"must be a non-empty string, got {json.dumps(value)}")
        return value

    def names(self, value: Any, key: str, allowed: tuple[str, ...]) -> frozenset[str]:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.fail(key, "must be a list of parameter names")
        bad = [v for v in value if v not in allowed]
        if bad:
            raise self.fail(key, f"unknown parameter {bad[0]!r}; allowed: {', '.join(allowed)}")
        return frozenset(value)


def _camera(r: _Reader, name: str, raw: Any) -> BundleCamera:
    key = f"cameras.{name}"
    d = r.mapping(raw, key)
    model_text = d.get("distortion", "none")
    try:
        model = AdditionalParameters(model_text)
    except ValueError:
        raise r.fail(
            f"{key}.distortion",
            f"must be one of {', '.join(m.value for m in AdditionalParameters)}, "
            f"got {json.dumps(model_text)}",
        ) from None
    affinity = d.get("affinity", False)
    if not isinstance(affinity, bool):
        raise r.fail(f"{key}.affinity", "must be true or false")
    names = interior_names(model, affinity)
    r.keys(d, key, _CAMERA_KEYS | set(names))
    if "c" not in d:
        raise r.fail(f"{key}.c", "the principal distance is required")
    values = {n: r.number(d[n], f"{key}.{n}") for n in names if n in d}
    fixed = r.names(d.get("fixed", []), f"{key}.fixed", names)
    std_raw = r.mapping(d.get("std", {}), f"{key}.std")
    std = {n: r.positive(v, f"{key}.std.{n}") for n, v in std_raw.items()}
    r.names(list(std), f"{key}.std", names)
    try:
        return BundleCamera(name, values, model, affinity, fixed, std)
    except InputError as exc:
        raise r.fail(f"{key}.{exc.field}" if exc.field else key, exc.detail) from None


def _image(r: _Reader, name: str, raw: Any, cameras: list[str]) -> BundleImage:
    key = f"images.{name}"
    d = r.mapping(raw, key)
    r.keys(d, key, _IMAGE_KEYS)
    if "camera" in d:
        camera = r.string(d["camera"], f"{key}.camera")
        if camera not in cameras:
            raise r.fail(f"{key}.camera", f"no camera named {camera!r}")
    elif len(cameras) == 1:
        camera = cameras[0]
    else:
        raise r.fail(f"{key}.camera", "required when the project has several cameras")
    given = [n for n in EXTERIOR_NAMES if n in d]
    exterior = None
    if given:
        if len(given) != 6:
            missing = [n for n in EXTERIOR_NAMES if n not in d]
            raise r.fail(
                f"{key}.{missing[0]}", "give all six of Xc, Yc, Zc, omega, kappa, phi or none"
            )
        v = {n: r.number(d[n], f"{key}.{n}") for n in EXTERIOR_NAMES}
        exterior = Exterior(v["Xc"], v["Yc"], v["Zc"], *(math.radians(v[a]) for a in _ANGLES))
    fixed = r.names(d.get("fixed", []), f"{key}.fixed", EXTERIOR_NAMES)
    std_raw = r.mapping(d.get("std", {}), f"{key}.std")
    r.names(list(std_raw), f"{key}.std", EXTERIOR_NAMES)
    std = {
        n: (
            math.radians(r.positive(s, f"{key}.std.{n}"))
            if n in _ANGLES
            else r.positive(s, f"{key}.std.{n}")
        )
        for n, s in std_raw.items()
    }
    try:
        return BundleImage(name, camera, exterior, fixed, std)
    except InputError as exc:
        raise r.fail(f"{key}.{exc.field}" if exc.field else key, exc.detail) from None


def _point(r: _Reader, name: str, raw: Any) -> tuple[list[float], list[bool], list[float]]:
    key = f"points.{name}"
    d = r.mapping(raw, key)
    r.keys(d, key, _POINT_KEYS)
    given = [a for a in "XYZ" if a in d]
    if given and len(given) != 3:
        missing = next(a for a in "XYZ" if a not in d)
        raise r.fail(f"{key}.{missing}", "give all three of X, Y, Z or none (to intersect)")
    xyz = [r.number(d[a], f"{key}.{a}") for a in "XYZ"] if given else [math.nan] * 3
    fixed_raw = d.get("fixed", [])
    if fixed_raw is True:
        fixed = [True] * 3
    else:
        names = r.names(fixed_raw, f"{key}.fixed", ("X", "Y", "Z"))
        fixed = [a in names for a in "XYZ"]
    std_raw = d.get("std")
    if std_raw is None:
        std = [math.nan] * 3
    elif isinstance(std_raw, list):
        if len(std_raw) != 3:
            raise r.fail(f"{key}.std", "must be a number or a list [sX, sY, sZ]")
        std = [
            math.nan if s is None else r.positive(s, f"{key}.std[{i}]")
            for i, s in enumerate(std_raw)
        ]
    else:
        s = r.positive(std_raw, f"{key}.std")
        std = [math.nan if f else s for f in fixed]
    for i, a in enumerate("XYZ"):
        if fixed[i] and not math.isnan(std[i]):
            raise r.fail(f"{key}.std", f"{a} is fixed and cannot also be weighted")
        if (fixed[i] or not math.isnan(std[i])) and not given:
            raise r.fail(f"{key}.{a}", "a fixed or weighted coordinate needs a value")
    return xyz, fixed, std


def parse_project(obj: Any, source: str = "<project>") -> tuple[BundleProblem, BundleOptions]:
    """Build the bundle problem and options from a parsed PROJECT.json object.

    Parameters
    ----------
    obj : Any
        The parsed JSON.
    source : str
        Name used in error messages.

    Returns
    -------
    (BundleProblem, BundleOptions)
    """
    r = _Reader(source)
    top = r.mapping(obj, "")
    r.keys(top, "", _TOP_KEYS)
    units = top.get("units", "mm, degrees")
    if not isinstance(units, str) or units.replace(" ", "").lower() != "mm,degrees":
        raise r.fail("units", f'must be "mm, degrees", got {json.dumps(units)}')
    for k in ("cameras", "images", "points", "observations"):
        if k not in top:
            raise r.fail(k, "required")
    cams_raw = r.mapping(top["cameras"], "cameras")
    if not cams_raw:
        raise r.fail("cameras", "at least one camera is required")
    cameras = tuple(_camera(r, n, v) for n, v in cams_raw.items())
    cam_names = [c.name for c in cameras]
    imgs_raw = r.mapping(top["images"], "images")
    if not imgs_raw:
        raise r.fail("images", "at least one image is required")
    images = tuple(_image(r, n, v, cam_names) for n, v in imgs_raw.items())
    pts_raw = r.mapping(top["points"], "points")
    point_names = list(pts_raw)
    rows = [_point(r, n, v) for n, v in pts_raw.items()]
    obs_raw = top["observations"]
    if not isinstance(obs_raw, list) or not obs_raw:
        raise r.fail("observations", "must be a non-empty list")
    img_index = {im.name: i for i, im in enumerate(images)}
    pt_index = {n: i for i, n in enumerate(point_names)}
    oi, op, xy, sd = [], [], [], []
    for n_obs, o in enumerate(obs_raw):
        key = f"observations[{n_obs}]"
        d = r.mapping(o, key)
        r.keys(d, key, _OBS_KEYS)
        for req in ("image", "point", "x", "y"):
            if req not in d:
                raise r.fail(f"{key}.{req}", "required")
        im = r.string(d["image"], f"{key}.image")
        pt = r.string(d["point"], f"{key}.point")
        if im not in img_index:
            raise r.fail(f"{key}.image", f"no image named {im!r}")
        if pt not in pt_index:
            # A point observed but not listed is an unknown point (intersected).
            pt_index[pt] = len(point_names)
            point_names.append(pt)
            rows.append(([math.nan] * 3, [False] * 3, [math.nan] * 3))
        oi.append(img_index[im])
        op.append(pt_index[pt])
        xy.append([r.number(d["x"], f"{key}.x"), r.number(d["y"], f"{key}.y")])
        s = d.get("std")
        if s is None:
            sd.append([math.nan, math.nan])
        elif isinstance(s, list) and len(s) == 2:
            sd.append([r.positive(v, f"{key}.std[{i}]") for i, v in enumerate(s)])
        else:
            v = r.positive(s, f"{key}.std")
            sd.append([v, v])
    try:
        points = PointSet(
            point_names,
            np.array([row[0] for row in rows]).reshape(-1, 3),
            np.array([row[1] for row in rows]).reshape(-1, 3),
            np.array([row[2] for row in rows]).reshape(-1, 3),
        )
        problem = BundleProblem(cameras, images, points, ObservationSet(oi, op, xy, sd))
    except InputError as exc:
        raise r.fail(exc.field or "", exc.detail) from None
    return problem, _options(r, top.get("options", {}))


def _options(r: _Reader, raw: Any) -> BundleOptions:
    d = r.mapping(raw, "options")
    r.keys(d, "options", _OPTION_KEYS)
    kw: dict[str, Any] = {}
    if "max_iterations" in d:
        v = d["max_iterations"]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise r.fail("options.max_iterations", "must be a positive integer")
        kw["max_iterations"] = v
    for k in ("threshold", "image_std", "alpha", "max_condition"):
        if k in d:
            kw[k] = r.positive(d[k], f"options.{k}")
    if "snooping" in d:
        try:
            kw["snooping"] = SnoopingTest(d["snooping"])
        except ValueError:
            raise r.fail("options.snooping", 'must be "tau" or "w"') from None
    if "covariance" in d:
        if not isinstance(d["covariance"], bool):
            raise r.fail("options.covariance", "must be true or false")
        kw["covariance"] = d["covariance"]
    try:
        return BundleOptions(**kw)
    except InputError as exc:
        raise r.fail(f"options.{exc.field}", exc.detail) from None


def read_project(path: str | Path) -> tuple[BundleProblem, BundleOptions]:
    """Read a PROJECT.json file; see :func:`parse_project`."""
    return parse_project(read_json(path), str(path))


# ---------------------------------------------------------------------------------------------
# output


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
    points = {
        n: {
            "X": pts.xyz[i, 0],
            "Y": pts.xyz[i, 1],
            "Z": pts.xyz[i, 2],
            "sX": pts.std[i, 0],
            "sY": pts.std[i, 1],
            "sZ": pts.std[i, 2],
        }
        for i, n in enumerate(pts.names)
    }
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
