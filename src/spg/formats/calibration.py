"""The calibration file: one camera's DLT calibration as JSON, written by ``spg calibrate --out``
and read by every command that needs a calibrated camera (§8.1.5: "the parameter file").

Format (version 1, every length in mm)::

    {
      "format": "spg-calibration",
      "version": 1,
      "units": "mm",
      "model": "dlt",
      "distortion": "none" | "k1" | "k1k2" | "k1k2k3" | "brown" | "full",
      "parameters": {"b11": …, …, "b33": …, "k1": …},      # the DLT (Eq. 2.50-2.51) + Eq. 2.45
      "std": {"b11": …, …},                                 # optional
      "pixel": {"sh": …, "sv": …, "cx": …, "cy": …, "width": …, "height": …} | null,
      "sigma0": …, "dof": …, "iterations": …, "condition": …,   # optional statistics
      "points": ["1", …], "removed": […],                   # optional
      "residuals": [{"id": "1", "vx": …, "vy": …}, …]       # optional
    }

``parameters`` must hold all of ``b11 … b33``; distortion coefficients absent from it are zero.
A file holding a rejected calibration (``"accepted": false``) is refused: only accepted
calibrations may replace a station's parameters (§8.1.5).  Every defect raises
:class:`~spg.errors.InputError` naming the file and the key.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spg.errors import CalibrationRejected, InputError
from spg.formats.text import read_json
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import B_NAMES, DistortionModel, DLTCamera
from spg.geometry.dlt_calibration import DLTCalibration
from spg.geometry.pixel import PixelGeometry
from spg.outputs import write_private_text

__all__ = [
    "FORMAT",
    "VERSION",
    "CalibrationFile",
    "calibration_to_dict",
    "load_calibration",
    "parse_calibration",
    "read_calibration",
    "save_calibration",
]

FORMAT = "spg-calibration"
VERSION = 1

_PIXEL_KEYS = ("sh", "sv", "cx", "cy", "width", "height")
_OPTIONAL_KEYS = {
    "std",
    "sigma0",
    "dof",
    "iterations",
    "condition",
    "points",
    "removed",
    "residuals",
    "accepted",
}
_KEYS = {"format", "version", "units", "model", "distortion", "parameters", "pixel"}


@dataclass(frozen=True)
class CalibrationFile:
    """A calibration file's content.

    Attributes
    ----------
    camera : DLTCamera
        The calibrated camera, with its distortion and pixel raster.
    distortion : DistortionModel
        Which coefficients were estimated.
    std : dict of str to float
        Standard deviations of the parameters (empty when the file has none).
    sigma0 : float or None
        A-posteriori σ̂0 of the calibration, image mm.
    dof : int or None
        Its degrees of freedom.
    source : str
        The file it was read from.
    """

    camera: DLTCamera
    distortion: DistortionModel
    std: dict[str, float]
    sigma0: float | None
    dof: int | None
    source: str


# ---------------------------------------------------------------------------------------------
# writing


def _finite_or_none(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _pixel_dict(pixel: PixelGeometry | None) -> dict[str, float | int] | None:
    if pixel is None:
        return None
    return {
        "sh": pixel.sh,
        "sv": pixel.sv,
        "cx": pixel.cx,
        "cy": pixel.cy,
        "width": int(pixel.width),
        "height": int(pixel.height),
    }


def calibration_to_dict(calibration: DLTCalibration | DLTCamera) -> dict[str, Any]:
    """The JSON object of a calibration (or of a bare camera, e.g. a simulated one).

    Raises
    ------
    CalibrationRejected
        For a calibration that was not accepted.
    """
    if isinstance(calibration, DLTCamera):
        camera = calibration
        d = camera.distortion or BrownDistortion()
        names = [n for n in BrownDistortion.NAMES if getattr(d, n) != 0.0]
        model = _model_covering(names)
        return {
            "format": FORMAT,
            "version": VERSION,
            "units": "mm",
            "model": "dlt",
            "distortion": model.value,
            "parameters": camera.parameters(model),
            "pixel": _pixel_dict(camera.pixel),
        }
    if not calibration.accepted or calibration.camera is None:
        raise CalibrationRejected(f"refusing to save a rejected calibration ({calibration.reason})")
    return {
        "format": FORMAT,
        "version": VERSION,
        "units": "mm",
        "model": "dlt",
        "distortion": calibration.distortion.value,
        "parameters": dict(calibration.parameters),
        "std": {k: _finite_or_none(v) for k, v in calibration.std.items()},
        "pixel": _pixel_dict(calibration.camera.pixel),
        "sigma0": _finite_or_none(calibration.sigma0),
        "dof": calibration.dof,
        "iterations": calibration.iterations,
        "condition": _finite_or_none(calibration.condition),
        "accepted": True,
        "points": list(calibration.ids),
        "removed": list(calibration.removed),
        "residuals": [
            {"id": i, "vx": float(v[0]), "vy": float(v[1])}
            for i, v in zip(calibration.ids, calibration.residuals, strict=True)
        ],
    }


def _model_covering(names: list[str]) -> DistortionModel:
    """The smallest model that has every non-zero coefficient of a bare camera."""
    for model in DistortionModel:  # declared from the smallest to FULL, which covers all
        if set(names) <= set(model.names):
            return model
    raise InputError(f"unknown distortion coefficients {names}")


def save_calibration(path: str | Path, calibration: DLTCalibration | DLTCamera) -> None:
    """Write a calibration file (see the module notes).

    Raises
    ------
    CalibrationRejected
        For a calibration that was not accepted (the file is left untouched).
    InputError
        When the file cannot be written.
    """
    data = calibration_to_dict(calibration)
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    p = Path(path)
    try:
        write_private_text(p, text)
    except OSError as exc:
        raise InputError(f"cannot write the calibration: {exc}", source=str(p)) from None


# ---------------------------------------------------------------------------------------------
# reading


#: Largest magnitude of any number in a calibration file: beyond it a value is nonsense and
#: would overflow the adjustment (b12 = 1e300 in an ``--initial`` file).
MAX_MAGNITUDE = 1e12


def _number(value: Any, source: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"must be a number, got {value!r}", source=source, field=key)
    if not math.isfinite(value):
        raise InputError("must be finite", source=source, field=key)
    if abs(value) > MAX_MAGNITUDE:
        raise InputError(
            f"{value:g} is out of range (|value| ≤ {MAX_MAGNITUDE:g})", source=source, field=key
        )
    return float(value)


def _statistics(data: Mapping[str, Any], source: str) -> None:
    """The optional statistics must be what the writer wrote: finite numbers, counts ≥ 0."""
    for key in ("iterations", "dof"):
        value = data.get(key)
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, int) or value < 0
        ):
            raise InputError(f"must be a whole number ≥ 0, got {value!r}", source=source, field=key)
    if data.get("condition") is not None:
        _number(data["condition"], source, "condition")
    residuals = data.get("residuals")
    if residuals is None:
        return
    if not isinstance(residuals, list):
        raise InputError("must be a list", source=source, field="residuals")
    for i, item in enumerate(residuals):
        if not isinstance(item, Mapping):
            raise InputError("must be an object", source=source, field=f"residuals[{i}]")
        for axis in ("vx", "vy"):
            if item.get(axis) is not None:
                _number(item[axis], source, f"residuals[{i}].{axis}")


def parse_calibration(data: Any, source: str = "<calibration>") -> CalibrationFile:
    """Validate a decoded calibration object; see the module notes for the format.

    Raises
    ------
    InputError
        Naming ``source`` and the offending key.
    """
    if not isinstance(data, Mapping):
        raise InputError("a calibration file must hold one JSON object", source=source)
    unknown = sorted(set(data) - _KEYS - _OPTIONAL_KEYS)
    if unknown:
        raise InputError(f"unknown key(s) {', '.join(unknown)}", source=source, field=unknown[0])
    for key in ("format", "version", "parameters"):
        if key not in data:
            raise InputError("missing", source=source, field=key)
    if data["format"] != FORMAT:
        raise InputError(
            f"must be {FORMAT!r}, got {data['format']!r}", source=source, field="format"
        )
    if data["version"] != VERSION or isinstance(data["version"], bool):
        raise InputError(
            f"version {data['version']!r} is not supported (this SPG reads {VERSION})",
            source=source,
            field="version",
        )
    if data.get("units", "mm") != "mm":
        raise InputError(f"must be 'mm', got {data['units']!r}", source=source, field="units")
    if data.get("model", "dlt") != "dlt":
        raise InputError(f"must be 'dlt', got {data['model']!r}", source=source, field="model")
    if data.get("accepted", True) is not True:
        raise InputError(
            "the file holds a rejected calibration; recalibrate the camera",
            source=source,
            field="accepted",
        )

    params = data["parameters"]
    if not isinstance(params, Mapping):
        raise InputError("must be an object", source=source, field="parameters")
    extra = sorted(set(params) - set(B_NAMES) - set(BrownDistortion.NAMES))
    if extra:
        raise InputError(
            f"unknown parameter(s) {', '.join(extra)}",
            source=source,
            field=f"parameters.{extra[0]}",
        )
    for name in B_NAMES:
        if name not in params:
            raise InputError("missing", source=source, field=f"parameters.{name}")
    b = [_number(params[name], source, f"parameters.{name}") for name in B_NAMES]
    coefficients = {
        name: _number(params[name], source, f"parameters.{name}")
        for name in BrownDistortion.NAMES
        if name in params
    }

    if "distortion" in data:
        try:
            model = DistortionModel(data["distortion"])
        except ValueError:
            raise InputError(
                f"must be one of {', '.join(m.value for m in DistortionModel)}, got "
                f"{data['distortion']!r}",
                source=source,
                field="distortion",
            ) from None
        missing = [n for n in model.names if n not in coefficients]
        if missing:
            raise InputError(
                f"distortion {model.value!r} needs {', '.join(missing)}",
                source=source,
                field=f"parameters.{missing[0]}",
            )
    else:
        model = _model_covering(list(coefficients))

    pixel = _parse_pixel(data.get("pixel"), source)
    std_raw = data.get("std", {}) or {}
    if not isinstance(std_raw, Mapping):
        raise InputError("must be an object", source=source, field="std")
    std = {
        str(k): (math.nan if v is None else _number(v, source, f"std.{k}"))
        for k, v in std_raw.items()
    }
    sigma0 = data.get("sigma0")
    if sigma0 is not None:
        sigma0 = _number(sigma0, source, "sigma0")
    dof = data.get("dof")
    if dof is not None and (isinstance(dof, bool) or not isinstance(dof, int)):
        raise InputError(f"must be an integer, got {dof!r}", source=source, field="dof")
    _statistics(data, source)

    distortion = BrownDistortion(**coefficients) if coefficients else None
    try:
        camera = DLTCamera(np.array(b), distortion, pixel)
    except InputError as exc:
        raise InputError(exc.detail, source=source, field="parameters") from None
    return CalibrationFile(camera, model, std, sigma0, dof, source)


def _parse_pixel(value: Any, source: str) -> PixelGeometry | None:
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise InputError("must be an object or null", source=source, field="pixel")
    for key in value:
        if key not in _PIXEL_KEYS:
            raise InputError("unknown key", source=source, field=f"pixel.{key}")
    for key in _PIXEL_KEYS:
        if key not in value:
            raise InputError("missing", source=source, field=f"pixel.{key}")
    numbers = {k: _number(value[k], source, f"pixel.{k}") for k in _PIXEL_KEYS}
    try:
        return PixelGeometry(
            sh=numbers["sh"],
            sv=numbers["sv"],
            cx=numbers["cx"],
            cy=numbers["cy"],
            width=int(numbers["width"]) if numbers["width"].is_integer() else -1,
            height=int(numbers["height"]) if numbers["height"].is_integer() else -1,
        )
    except InputError as exc:
        raise InputError(exc.detail, source=source, field=f"pixel.{exc.field}") from None


def read_calibration(path: str | Path) -> CalibrationFile:
    """Read and validate a calibration file.

    Raises
    ------
    InputError
        When the file is missing, unreadable, not JSON (with the line) or not a valid
        calibration (with the key).
    """
    # Non-finite numbers are decoded, so that the parser refuses them naming the key.
    return parse_calibration(read_json(path, finite=False), str(Path(path)))


def load_calibration(path: str | Path) -> DLTCamera:
    """The camera of a calibration file (see :func:`read_calibration`)."""
    return read_calibration(path).camera
