"""The shared file writer: every file SPG creates is readable by its owner only (issue 13).

Reports, plans, calibration files, point files, exports (DICOM, images, plots) and records hold
patient identifiers or what leads to them, so every file SPG writes — each ``--out`` of the CLI,
the demo's reports, the calibration directory, a recording's index — goes through
:func:`private_file` (or its two shorthands) and is created with mode ``0600``, whatever the
process's umask.  The records database, its key, anchor and journal are created ``0600`` by the
store itself (:func:`spg.store.keys.create_private`).

The file is written beside its target under a temporary name (created ``0600`` by
:func:`tempfile.mkstemp`), flushed to disk and then renamed over the target in one step, so a
reader never sees half a file, a crash leaves the previous file whole, and a file that existed
with wider permissions is replaced by an owner-only one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, Literal

__all__ = ["PRIVATE_MODE", "private_file", "write_private_bytes", "write_private_text"]

#: The mode of every file SPG creates: read and write for its owner, nothing for anyone else.
PRIVATE_MODE = 0o600


@contextlib.contextmanager
def private_file(
    path: str | os.PathLike[str],
    mode: Literal["w", "wb"] = "w",
    *,
    encoding: str = "utf-8",
    newline: str | None = None,
) -> Iterator[IO[Any]]:
    """Open ``path`` for writing as a new owner-only (``0600``) file, put in place on success.

    Parameters
    ----------
    path : str or path-like
        The file to create or replace; its directory must exist.
    mode : {"w", "wb"}
        Text (with ``encoding`` and ``newline``, as :func:`open` takes them) or binary.

    Yields
    ------
    file object
        Write to it; when the ``with`` block ends normally the file is flushed, synced and
        renamed over ``path``.  If the block raises, ``path`` is left as it was.

    Raises
    ------
    OSError
        The directory is missing or not writable, the disk is full (``path`` left as it was).
    """
    target = Path(path)
    fd, temporary = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    try:
        os.fchmod(fd, PRIVATE_MODE)  # mkstemp's mode already; said explicitly
        text = "b" not in mode
        with os.fdopen(
            fd, mode, encoding=encoding if text else None, newline=newline if text else None
        ) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(temporary)
        raise


def write_private_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` as an owner-only file (see :func:`private_file`)."""
    with private_file(path, "w", encoding=encoding) as handle:
        handle.write(text)


def write_private_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` as an owner-only file (see :func:`private_file`)."""
    with private_file(path, "wb") as handle:
        handle.write(data)
