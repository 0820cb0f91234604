"""The bundle-adjustment project file: the PROJECT.json reader (the result's JSON and text report
are :mod:`spg.report.bundle`).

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

from spg.errors import InputError
from spg.formats.text import read_json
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
from spg.geometry.camera import Exterior

__all__ = ["parse_project", "read_project"]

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
    "blas_threads",
}
_TOP_KEYS = {"units", "cameras", "images", "points", "observations", "options"}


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
    if "blas_threads" in d:
        kw["blas_threads"] = d["blas_threads"]  # validated by BundleOptions
    try:
        return BundleOptions(**kw)
    except InputError as exc:
        raise r.fail(f"options.{exc.field}", exc.detail) from None


def read_project(path: str | Path) -> tuple[BundleProblem, BundleOptions]:
    """Read a PROJECT.json file; see :func:`parse_project`."""
    return parse_project(read_json(path), str(path))
