"""A camera's lens for ``room.toml`` (``[[cameras]] lens``): a calibration or a bundle result.

Two files SPG writes are read:

* a calibration file (:mod:`spg.formats.calibration`: ``spg calibrate --save``, or a station's
  parameter file): a whole DLT camera (Eq. 2.50), interior and exterior orientation together;
* the ``spg bundle --json`` result: the interior orientation of one of its cameras (``c``,
  ``xp``, ``yp`` in mm and, for the Brown model, ``k1 … p2``, Eq. 2.45); the camera's
  station then gives the exterior orientation.

Every defect raises :class:`~spg.errors.InputError` naming the file and the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from spg.errors import InputError
from spg.formats.calibration import parse_calibration
from spg.formats.text import read_json
from spg.geometry.camera import Interior
from spg.geometry.distortion import BrownDistortion
from spg.geometry.dlt import DLTCamera

__all__ = ["LensFile", "read_lens"]


@dataclass(frozen=True)
class LensFile:
    """What a lens file gives: a whole DLT camera, or an interior orientation.

    Attributes
    ----------
    dlt : DLTCamera or None
        From a calibration file.
    interior : Interior or None
        From a bundle result (principal distance and point in mm, distortion).
    source : str
    """

    dlt: DLTCamera | None
    interior: Interior | None
    source: str


def _number(entry: dict[str, Any], key: str, source: str, where: str, default: float) -> float:
    value = entry.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"must be a finite number, got {value!r}", source=source, field=where)
    return float(value)


def _bundle_interior(cameras: Any, name: str | None, source: str) -> Interior:
    if not isinstance(cameras, dict) or not cameras:
        raise InputError("must be a non-empty object", source=source, field="cameras")
    if name is None:
        if len(cameras) != 1:
            raise InputError(
                f"the result has cameras {', '.join(sorted(cameras))}: name one with lens_camera",
                source=source,
                field="cameras",
            )
        name = next(iter(cameras))
    if name not in cameras:
        raise InputError(
            f"no camera {name!r} (cameras: {', '.join(sorted(cameras))})",
            source=source,
            field="cameras",
        )
    entry = cameras[name]
    where = f"cameras.{name}"
    if not isinstance(entry, dict):
        raise InputError("must be an object", source=source, field=where)
    c = _number(entry, "c", source, f"{where}.c", math.nan)
    if c == 0.0:
        raise InputError("the principal distance is 0", source=source, field=f"{where}.c")
    distortion = None
    if entry.get("distortion") == "brown":
        distortion = BrownDistortion(
            **{k: _number(entry, k, source, f"{where}.{k}", 0.0) for k in BrownDistortion.NAMES}
        )
    return Interior(
        c=c,
        xp=_number(entry, "xp", source, f"{where}.xp", 0.0),
        yp=_number(entry, "yp", source, f"{where}.yp", 0.0),
        distortion=distortion,
    )


def read_lens(path: str | Path, camera: str | None = None) -> LensFile:
    """Read a lens file: a calibration file, or a bundle result's camera ``camera``.

    Parameters
    ----------
    path : str or Path
    camera : str, optional
        The bundle result's camera (default: its only one).  Not allowed for a calibration.

    Raises
    ------
    InputError
        Unreadable, neither kind of file, or a bad value (naming the key).
    """
    source = str(path)
    data = read_json(path, finite=False)
    if isinstance(data, dict) and "cameras" in data and "images" in data:
        return LensFile(None, _bundle_interior(data["cameras"], camera, source), source)
    if camera is not None:
        raise InputError(
            "lens_camera applies to a bundle result; this is a calibration file", source=source
        )
    return LensFile(parse_calibration(data, source).camera, None, source)
