"""Compile SPG's native kernels: every ``*.c`` beside this file into one shared library.

Used by the package build (``hatch_build.py`` at the repository root, run by ``uv sync`` and by
any wheel build) and by hand (``uv run python -m spg.native.build``).  The library is plain C99
with a C ABI and no Python headers; :mod:`spg.native` loads it with :mod:`ctypes`.  The build
stamps the library with a hash of the sources it was compiled from, so that a library left from
older sources is never loaded (:func:`spg.native.status` says so instead).

This module imports nothing but the standard library: the build hook loads it by file path
before the package is installed.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

__all__ = ["NATIVE_DIR", "build", "library_name", "sources_digest"]

NATIVE_DIR = Path(__file__).resolve().parent

#: Optimisation without assumptions about the processor beyond the platform's baseline, so that
#: a library built on one machine runs on every machine of its platform.
CFLAGS = ("-O3", "-std=c99", "-fPIC", "-shared", "-fno-math-errno", "-Wall", "-Werror")


def library_name() -> str:
    """The shared library's file name on this platform (``libspgnative.so`` on Linux)."""
    if sys.platform == "darwin":
        return "libspgnative.dylib"
    if sys.platform == "win32":
        return "spgnative.dll"
    return "libspgnative.so"


def _sources(directory: Path) -> list[Path]:
    return sorted([*directory.glob("*.c"), *directory.glob("*.h")])


def sources_digest(directory: Path = NATIVE_DIR) -> str:
    """SHA-256 over the names and contents of the C sources and headers in *directory*."""
    digest = hashlib.sha256()
    for path in _sources(directory):
        digest.update(path.name.encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()


def build(directory: Path = NATIVE_DIR, *, compiler: str | None = None) -> Path:
    """Compile the C sources in *directory* into its shared library and return the library's path.

    Parameters
    ----------
    directory : Path
        Folder holding the ``*.c`` and ``*.h`` sources; the library is written beside them,
        atomically (a process loading it meanwhile sees the old library or the new one).
    compiler : str, optional
        The C compiler command; default ``$CC``, else the one Python was built with, else ``cc``.

    Raises
    ------
    RuntimeError
        When there are no sources, no compiler, or the compiler fails (its output is included).
    """
    sources = [path for path in _sources(directory) if path.suffix == ".c"]
    if not sources:
        raise RuntimeError(f"no C sources in {directory}")
    command = shlex.split(
        compiler or os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    )
    target = directory / library_name()
    with tempfile.TemporaryDirectory(dir=directory) as scratch:
        partial = Path(scratch) / library_name()
        argv = [
            *command,
            *CFLAGS,
            f'-DSPG_NATIVE_SOURCES="{sources_digest(directory)}"',
            "-o",
            str(partial),
            *(str(path) for path in sources),
            "-lm",
        ]
        try:
            result = subprocess.run(argv, capture_output=True, text=True, check=False)
        except OSError as error:
            raise RuntimeError(f"no C compiler ({command[0]}): {error}") from error
        if result.returncode != 0:
            raise RuntimeError(
                f"{' '.join(argv)} failed ({result.returncode}):\n{result.stdout}{result.stderr}"
            )
        os.replace(partial, target)
    return target


if __name__ == "__main__":  # pragma: no cover - the developer's by-hand build
    print(build())
