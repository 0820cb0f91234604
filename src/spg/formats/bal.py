"""BAL files: the "Bundle Adjustment in the Large" problem format (read and write).

A BAL file (grail.cs.washington.edu/projects/bal) is plain text::

    <num_cameras> <num_points> <num_observations>
    <camera_index> <point_index> <x> <y>          one line per observation
    ...
    <camera parameter>                            9 per camera: ω (3), t (3), f, k1, k2
    ...
    <point coordinate>                            3 per point
    ...

Indices are 0-based; ``x``, ``y`` are pixels from the image centre (the camera model is in
:mod:`spg.geometry.bundle.bal`).  The parameters are one per line in the published files; this
reader accepts them separated by any whitespace.  The file goes through the bounded reader
:mod:`spg.inputs` (64 MiB at most); every defect is an :class:`~spg.errors.InputError` naming the
file and the line: a header that is not three counts, a short or long observation line, an index
out of range, a number that is not finite, too few or too many parameters.  Every camera and
every point must be observed.

:func:`write_bal` writes the same format with every number to 17 significant digits, so that
reading it back gives the same floats.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from spg import inputs
from spg.errors import InputError
from spg.geometry.bundle.bal import BALProblem

__all__ = ["MAX_BAL_COUNT", "format_bal", "parse_bal", "read_bal", "write_bal"]

#: Largest count in a BAL header (cameras, points or observations).
MAX_BAL_COUNT = 50_000_000


def _count(field: str, what: str, source: str) -> int:
    try:
        value = int(field)
    except ValueError:
        raise InputError(
            f"the header's {what} ({field[:40]!r}) is not a whole number", source=source, line=1
        ) from None
    if not 0 < value <= MAX_BAL_COUNT:
        raise InputError(
            f"the header's {what} {value} is outside 1 … {MAX_BAL_COUNT:,}", source=source, line=1
        )
    return value


def _bad_observation(fields: list[str], n_cam: int, n_pt: int) -> str | None:
    """What is wrong with one observation line (``None`` if nothing)."""
    if len(fields) != 4:
        return f"expected an observation 'camera point x y', found {len(fields)} field(s)"
    for position, (field, what, limit) in enumerate(
        ((fields[0], "camera", n_cam), (fields[1], "point", n_pt)), start=1
    ):
        try:
            index = int(field)
        except ValueError:
            return f"field {position} ({field[:40]!r}): the {what} index is not a whole number"
        if not 0 <= index < limit:
            return (
                f"field {position}: {what} index {index} is outside 0 … {limit - 1} "
                f"(the header's {limit} {what}s)"
            )
    for position, field in enumerate(fields[2:], start=3):
        try:
            value = float(field)
        except ValueError:
            return f"field {position} ({field[:40]!r}) is not a number"
        if not math.isfinite(value):
            return f"field {position} ({field[:40]!r}) is not finite"
    return None


def parse_bal(text: str, source: str) -> BALProblem:
    """Parse the text of a BAL file (see the module notes).

    Parameters
    ----------
    text : str
        The file's content.
    source : str
        Its name, for the messages.

    Returns
    -------
    BALProblem

    Raises
    ------
    InputError
        Naming ``source`` and the line of the first defect.
    """
    lines = text.splitlines()
    if not lines or not lines[0].split():
        raise InputError(
            "empty: expected the header 'cameras points observations'", source=source, line=1
        )
    header = lines[0].split()
    if len(header) != 3:
        raise InputError(
            f"expected the header 'cameras points observations', found {len(header)} field(s)",
            source=source,
            line=1,
        )
    n_cam = _count(header[0], "number of cameras", source)
    n_pt = _count(header[1], "number of points", source)
    n_obs = _count(header[2], "number of observations", source)
    if len(lines) < 1 + n_obs:
        raise InputError(
            f"the file ends after {len(lines) - 1} of the header's {n_obs} observations",
            source=source,
            line=len(lines) + 1,
        )
    obs_lines = lines[1 : 1 + n_obs]
    tokens = " ".join(obs_lines).split()
    table: np.ndarray | None = None
    if len(tokens) == 4 * n_obs:
        try:
            table = np.array(tokens, dtype=np.float64).reshape(n_obs, 4)
        except ValueError:
            table = None
    ok = table is not None and bool(np.all(np.isfinite(table)))
    if ok:
        assert table is not None
        idx = table[:, :2]
        ok = bool(
            np.all(idx == np.round(idx))
            and np.all((idx[:, 0] >= 0) & (idx[:, 0] < n_cam))
            and np.all((idx[:, 1] >= 0) & (idx[:, 1] < n_pt))
        )
    if not ok:  # find and name the first bad line
        for number, line in enumerate(obs_lines, start=2):
            problem = _bad_observation(line.split(), n_cam, n_pt)
            if problem is not None:
                raise InputError(problem, source=source, line=number)
        raise InputError("the observations cannot be read", source=source)  # pragma: no cover
    assert table is not None
    camera_index = table[:, 0].astype(np.int64)
    point_index = table[:, 1].astype(np.int64)

    need = 9 * n_cam + 3 * n_pt
    first_param = 2 + n_obs  # 1-based line number of the first parameter line
    values: list[str] = []
    line_of: list[int] = []
    for number, line in enumerate(lines[1 + n_obs :], start=first_param):
        fields = line.split()
        values.extend(fields)
        line_of.extend([number] * len(fields))
    if len(values) < need:
        raise InputError(
            f"expected {need} parameters (9 per camera, 3 per point), found {len(values)}",
            source=source,
            line=len(lines) + 1,
        )
    if len(values) > need:
        raise InputError(
            f"unexpected content after the {need} parameters (9 per camera, 3 per point)",
            source=source,
            line=line_of[need],
        )
    try:
        params = np.array(values, dtype=np.float64)
    except ValueError:
        params = None
    if params is None or not np.all(np.isfinite(params)):
        for value, number in zip(values, line_of, strict=True):
            try:
                bad = not math.isfinite(float(value))
            except ValueError:
                raise InputError(
                    f"{value[:40]!r} is not a number", source=source, line=number
                ) from None
            if bad:
                raise InputError(f"{value[:40]!r} is not finite", source=source, line=number)
    assert params is not None
    cameras = params[: 9 * n_cam].reshape(n_cam, 9)
    points = params[9 * n_cam :].reshape(n_pt, 3)
    for what, index, n in (("camera", camera_index, n_cam), ("point", point_index, n_pt)):
        seen = np.bincount(index, minlength=n)
        missing = np.flatnonzero(seen == 0)
        if missing.size:
            raise InputError(
                f"{what} {int(missing[0])} (0-based) has no observation: nothing determines it",
                source=source,
            )
    return BALProblem(camera_index, point_index, table[:, 2:].copy(), cameras, points)


def read_bal(path: str | Path) -> BALProblem:
    """Read a BAL file through the bounded reader (:func:`spg.inputs.read_text`).

    Raises
    ------
    InputError
        Naming the file and the line (see :func:`parse_bal`).
    """
    return parse_bal(inputs.read_text(path), str(path))


def format_bal(problem: BALProblem) -> str:
    """The BAL text of ``problem`` (numbers to 17 significant digits: they read back exactly)."""
    out = [f"{problem.n_cameras} {problem.n_points} {len(problem.camera_index)}"]
    out.extend(
        f"{c} {p} {x:.17g} {y:.17g}"
        for c, p, (x, y) in zip(
            problem.camera_index.tolist(),
            problem.point_index.tolist(),
            problem.observations.tolist(),
            strict=True,
        )
    )
    out.extend(f"{v:.17g}" for v in problem.cameras.ravel().tolist())
    out.extend(f"{v:.17g}" for v in problem.points.ravel().tolist())
    return "\n".join(out) + "\n"


def write_bal(path: str | Path, problem: BALProblem) -> None:
    """Write ``problem`` as a BAL file.

    Raises
    ------
    InputError
        The file cannot be written (naming it).
    """
    try:
        Path(path).write_text(format_bal(problem), encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot write the file: {exc.strerror}", source=str(path)) from None
