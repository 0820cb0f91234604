"""The shared file reader: inputs that cannot hurt (limits on size, nesting, numbers, pixels).

Every file SPG reads (points, plans, surveys, calibration and bundle files, scenes, images,
``room.toml``) goes through these functions, so a hostile or broken file ends in one clear
:class:`~spg.errors.InputError` naming it — never a traceback, a hang or memory exhausted:

=========================  ===========================================================
regular files only         a device (``/dev/zero``, ``/dev/urandom``), FIFO or directory
                           is refused before a byte is read
:data:`MAX_TEXT_BYTES`     64 MiB for a text file (``room.toml``: :data:`MAX_CONFIG_BYTES`)
:data:`MAX_NESTING`        64 levels of JSON or TOML arrays and tables
:data:`MAX_INT_DIGITS`     18 digits for an integer (a 64-bit integer has 19)
finite numbers             ``NaN``, ``Infinity`` and numbers beyond the float range
                           (``1e400``) are refused in JSON (or left to a parser that
                           refuses them naming the key); TOML's parser checks ranges
:data:`MAX_IMAGE_PIXELS`   64 Mpx for an image (checked in the header, before decoding)
=========================  ===========================================================

The limits are far above anything the thesis' workflow needs (tens of targets, images of
512 × 512 to 4096 × 4096 pixels, files of kilobytes).  Further limits are where the work is
bounded: the points of a file (:data:`spg.formats.points.MAX_POINTS`) and the blobs of an image
(docs/RELIABILITY.md).
"""

from __future__ import annotations

import json
import math
import os
import stat
import tomllib
from pathlib import Path
from typing import Any

from spg.errors import InputError

__all__ = [
    "MAX_CONFIG_BYTES",
    "MAX_IMAGE_PIXELS",
    "MAX_INT_DIGITS",
    "MAX_NESTING",
    "MAX_TEXT_BYTES",
    "check_image_size",
    "parse_json",
    "parse_toml",
    "read_bytes",
    "read_json",
    "read_text",
]

#: Largest text file read, bytes.
MAX_TEXT_BYTES = 64 * 1024 * 1024
#: Largest ``room.toml``, bytes.
MAX_CONFIG_BYTES = 1024 * 1024
#: Deepest nesting of arrays and objects/tables in JSON or TOML.
MAX_NESTING = 64
#: Most digits of an integer in JSON or TOML.
MAX_INT_DIGITS = 18
#: Largest image, pixels (width × height), checked before the image is decoded.
MAX_IMAGE_PIXELS = 64 * 1024 * 1024


def read_bytes(path: str | Path, *, max_bytes: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` of them.

    Raises
    ------
    InputError
        Naming the file: missing, unreadable, not a regular file, or larger than the limit.
    """
    source = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC | os.O_NONBLOCK)
    except FileNotFoundError:
        raise InputError("no such file", source=source) from None
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror}", source=source) from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise InputError("cannot read the file: it is a directory", source=source)
        if not stat.S_ISREG(info.st_mode):
            raise InputError(
                "cannot read the file: not a regular file (a device or pipe); SPG reads "
                "regular files only",
                source=source,
            )
        if info.st_size > max_bytes:
            raise InputError(
                f"cannot read the file: {info.st_size:,} bytes, more than the limit of "
                f"{max_bytes:,} bytes",
                source=source,
            )
        with os.fdopen(fd, "rb", closefd=False) as handle:
            data = handle.read(max_bytes + 1)
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror}", source=source) from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:  # it grew while being read
        raise InputError(f"is more than the limit of {max_bytes:,} bytes", source=source)
    return data


def read_text(path: str | Path, *, max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The UTF-8 text of the regular file ``path`` (see :func:`read_bytes`)."""
    data = read_bytes(path, max_bytes=max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"not a UTF-8 text file (byte {exc.start}): cannot read the file", source=str(path)
        ) from None


def _int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise ValueError(f"an integer of {len(text.lstrip('-'))} digits is out of range")
    return int(text)


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"the number {text[:40]} is out of range")
    return value


def _constant(name: str) -> float:
    raise ValueError(f"{name} is not a number SPG accepts (finite numbers only)")


def parse_json(text: str, source: str, *, finite: bool = True) -> Any:
    """Parse JSON ``text`` within the limits above.

    With ``finite=False`` the literals ``NaN`` and ``±Infinity`` (and numbers beyond the float
    range) are decoded as such, for a parser that refuses them itself naming the key.

    Raises
    ------
    InputError
        Naming ``source`` (and the line): not JSON, nested too deeply, an integer too long, a
        non-finite number.
    """
    try:
        if finite:
            data = json.loads(text, parse_int=_int, parse_float=_float, parse_constant=_constant)
        else:
            data = json.loads(text, parse_int=_int)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc.msg}", source=source, line=exc.lineno) from None
    except RecursionError:
        raise InputError(
            f"nested more deeply than the limit of {MAX_NESTING} levels", source=source
        ) from None
    except ValueError as exc:
        raise InputError(f"not valid JSON: {exc}", source=source) from None
    _check_values(data, source, 0)
    return data


def read_json(path: str | Path, *, max_bytes: int = MAX_TEXT_BYTES, finite: bool = True) -> Any:
    """Read and parse a JSON file (see :func:`read_text` and :func:`parse_json`)."""
    return parse_json(read_text(path, max_bytes=max_bytes), str(path), finite=finite)


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML ``text`` within the limits above.

    Raises
    ------
    InputError
        Naming ``source``: not TOML (with the line), nested too deeply, an integer too long.
    """
    try:
        data = tomllib.loads(text)  # floats are range-checked by the parser, naming the key
    except tomllib.TOMLDecodeError as exc:
        line = getattr(exc, "lineno", None)
        raise InputError(f"not valid TOML: {exc}", source=source, line=line) from None
    except RecursionError:
        raise InputError(
            f"nested more deeply than the limit of {MAX_NESTING} levels", source=source
        ) from None
    except ValueError as exc:  # e.g. an integer of thousands of digits, a float beyond range
        raise InputError(f"not valid TOML: {exc}", source=source) from None
    _check_values(data, source, 0)
    return data


def _check_values(value: Any, source: str, depth: int) -> None:
    """Refuse nesting deeper than :data:`MAX_NESTING` and integers beyond the digit limit."""
    if isinstance(value, bool):
        return
    if isinstance(value, int):
        if abs(value) >= 10**MAX_INT_DIGITS:
            raise InputError(
                f"an integer of more than {MAX_INT_DIGITS} digits is out of range", source=source
            )
        return
    if isinstance(value, dict | list):
        if depth >= MAX_NESTING:
            raise InputError(
                f"nested more deeply than the limit of {MAX_NESTING} levels", source=source
            )
        items = value.values() if isinstance(value, dict) else value
        for item in items:
            _check_values(item, source, depth + 1)


def check_image_size(width: int, height: int, source: str) -> None:
    """Refuse an image larger than :data:`MAX_IMAGE_PIXELS` (before it is decoded)."""
    if width <= 0 or height <= 0:
        raise InputError(f"claims an empty image ({width} × {height} pixels)", source=source)
    if width * height > MAX_IMAGE_PIXELS:
        raise InputError(
            f"claims {width} × {height} pixels ({width * height / 1e6:.0f} Mpx), more than "
            f"the limit of {MAX_IMAGE_PIXELS / 1e6:.0f} Mpx",
            source=source,
        )
