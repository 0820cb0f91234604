"""The anchor file: the head of the audit chain, kept outside the database.

A chain inside the database cannot show that its newest entries were removed together with their
rows, nor that the whole file was replaced by an older copy.  So after every committed write the
store appends the new head to an append-only text file beside the database (``<database>.anchor``,
or ``$SPG_ANCHOR``), one JSON line per write::

    {"at": "2024-05-06T08:30:00.000000+00:00", "hash": "3f1c…", "index": 412, "mac": "…"}

``mac`` is the HMAC-SHA256 (:mod:`spg.store.keys`) of the canonical JSON of the other three
fields, so a line cannot be forged without the key.  :func:`spg.store.audit.verify` then requires
every anchored entry to be in the database with the anchored hash.  The file is created ``0600``
and opened only with ``O_APPEND``; for more, keep it on another machine (``$SPG_ANCHOR`` on a
mounted share) or make it append-only in the file system (``chattr +a``).  Every printed report
also shows the head, a third copy no writer of the machine can reach.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from pathlib import Path

from spg.store.keys import create_private, mac

__all__ = ["ANCHOR_ENV", "Anchor", "anchor_path_for", "append_anchor", "read_anchors"]

#: Environment variable naming the anchor file (else it sits beside the database).
ANCHOR_ENV = "SPG_ANCHOR"

#: Longest line accepted when reading the anchor file, bytes (a line is about 190).
_MAX_LINE = 1024


@dataclasses.dataclass(frozen=True)
class Anchor:
    """One anchored head: the chain had entry ``index`` with ``hash`` at time ``at``."""

    line: int
    index: int
    hash: str
    at: str


def anchor_path_for(
    database: str | os.PathLike[str], environ: Mapping[str, str] | None = None
) -> Path:
    """The anchor file of ``database``: ``$SPG_ANCHOR``, else ``<database>.anchor`` beside it."""
    env = os.environ if environ is None else environ
    configured = env.get(ANCHOR_ENV)
    if configured:
        return Path(configured)
    path = Path(database)
    return path.with_name(path.name + ".anchor")


def _message(index: int, digest: str, at: str) -> str:
    from spg.store.audit import canonical_json

    return canonical_json({"anchor": "spg", "at": at, "hash": digest, "index": index})


def append_anchor(path: Path, key: bytes, index: int, digest: str, at: str) -> None:
    """Append one authenticated head to the anchor file (created ``0600`` on first use)."""
    from spg.store.audit import canonical_json

    line = canonical_json(
        {"at": at, "hash": digest, "index": index, "mac": mac(key, _message(index, digest, at))}
    )
    try:
        fd = create_private(path)
    except FileExistsError:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CLOEXEC)
    try:
        os.lseek(fd, 0, os.SEEK_END)
        os.write(fd, (line + "\n").encode("utf-8"))
    finally:
        os.close(fd)


def read_anchors(path: Path, key: bytes) -> tuple[list[Anchor], str | None]:
    """Read and authenticate every line of the anchor file.

    Returns
    -------
    anchors : list of Anchor
        The lines read before the first bad one, in file order.
    problem : str or None
        What is wrong with the first bad line (not JSON, missing fields, wrong MAC), or ``None``.
    """
    anchors: list[Anchor] = []
    with path.open("rb") as handle:
        for number, raw in enumerate(handle, start=1):
            if len(raw) > _MAX_LINE or not raw.endswith(b"\n"):
                # A line cut short by a crash while appending is harmless only as the last line.
                if not raw.endswith(b"\n") and len(raw) <= _MAX_LINE:
                    break
                return anchors, f"anchor file {path}, line {number}: too long"
            try:
                body = json.loads(raw)
                index, digest, at, tag = body["index"], body["hash"], body["at"], body["mac"]
                if not (
                    type(index) is int
                    and isinstance(digest, str)
                    and isinstance(at, str)
                    and isinstance(tag, str)
                ):
                    raise TypeError
            except (ValueError, KeyError, TypeError):
                return anchors, f"anchor file {path}, line {number}: not an anchor line"
            if tag != mac(key, _message(index, digest, at)):
                return anchors, (
                    f"anchor file {path}, line {number}: not authenticated by the records key "
                    "(forged, or written with another key)"
                )
            anchors.append(Anchor(number, index, digest, at))
    return anchors, None
