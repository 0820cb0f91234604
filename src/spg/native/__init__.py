"""SPG's native kernels: a small C library for the few loops that numpy cannot vectorise well.

The library (``libspgnative.so``, plain C99, C ABI) is compiled from the ``*.c`` files of this
package when the package is installed (``hatch_build.py``, run by ``uv sync``), and loaded here
with :mod:`ctypes`.  Every kernel has a numpy implementation that stays the reference: the tests
compare the two, and the numpy one runs wherever the library is absent — no C compiler at install
time, a library built from other sources, or ``SPG_NATIVE=0`` (or ``off``, ``false``, ``no``) in
the environment.  Which one ran is visible to the user through :func:`status` (the benchmarks
and the run records name it).

Layer: below :mod:`spg.geometry`; imports only the standard library.
"""

from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from spg.native.build import NATIVE_DIR, library_name, sources_digest

__all__ = ["ABI", "NativeStatus", "library", "load", "status"]

#: Values of ``SPG_NATIVE`` (any case) that disable the library: the numpy paths run.
_OFF = frozenset({"0", "false", "no", "off"})

#: The calling conventions this module and its users expect (``SPG_NATIVE_ABI`` in abi.c).
ABI = 1


@dataclass(frozen=True)
class NativeStatus:
    """Whether the native library is in use, and why not when it is not.

    Attributes
    ----------
    available : bool
        True when the library was loaded and matches this package's sources.
    path : Path
        Where the library is (or would be).
    reason : str
        ``"loaded"``, or what is missing or wrong, naming the remedy.
    """

    available: bool
    path: Path
    reason: str


def load(directory: Path = NATIVE_DIR) -> tuple[ctypes.CDLL | None, NativeStatus]:
    """Load the library in *directory* if it is there, current and not disabled.

    Never raises for a missing or unusable library: the status says what is wrong and the
    callers use their numpy implementations.
    """
    path = directory / library_name()
    switch = os.environ.get("SPG_NATIVE", "1").strip()
    if switch.lower() in _OFF:
        return None, NativeStatus(False, path, f"disabled by SPG_NATIVE={switch}")
    rebuild = "rebuild it with `uv sync --reinstall-package spg-positioning` (needs a C compiler)"
    if not path.exists():
        return None, NativeStatus(False, path, f"not built; {rebuild}")
    try:
        lib = ctypes.CDLL(str(path))
        lib.spg_native_abi.restype = ctypes.c_int
        lib.spg_native_sources.restype = ctypes.c_char_p
        abi = int(lib.spg_native_abi())
        built_from = (lib.spg_native_sources() or b"").decode("ascii", "replace")
    except (OSError, AttributeError) as error:
        return None, NativeStatus(False, path, f"cannot be loaded ({error}); {rebuild}")
    if abi != ABI:
        return None, NativeStatus(False, path, f"ABI {abi}, expected {ABI}; {rebuild}")
    if built_from != sources_digest(directory):
        return None, NativeStatus(False, path, f"built from other sources; {rebuild}")
    return lib, NativeStatus(True, path, "loaded")


@cache
def _loaded() -> tuple[ctypes.CDLL | None, NativeStatus]:
    return load()


def library() -> ctypes.CDLL | None:
    """The loaded native library, or None when it is absent (see :func:`status`)."""
    return _loaded()[0]


def status() -> NativeStatus:
    """Whether the native library is in use in this process, and why not when it is not."""
    return _loaded()[1]
