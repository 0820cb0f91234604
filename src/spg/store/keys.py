"""The secret key that authenticates the audit chain, and owner-only files.

The SHA-256 chain of :mod:`spg.store.audit` shows that entries were changed, but anyone who can
write the file can also recompute every hash.  So each entry also carries an HMAC-SHA256 (stdlib
:mod:`hmac`) under a 256-bit key that is kept **outside** the database: a forger who lacks the key
cannot produce an entry that verifies.

The key file is ``$SPG_RECORDS_KEY`` when that is set, else ``<database>.key`` beside the database
(``spg-records.sqlite.key``); for a server database (PostgreSQL, given by URL) the files that go
with it are named after the server and the database in the current directory
(:func:`spg.store.engine.local_base`: ``db-host_5432_records.key``), where
:func:`spg.store.local_directory` puts a server database's other files.  It is created on
first use with mode ``0600`` and holds 64 hex digits.  A key file that others may read or write
is refused: it would no longer prove anything.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
from collections.abc import Mapping
from pathlib import Path

from spg.errors import InputError

__all__ = [
    "KEY_ENV",
    "create_private",
    "key_id",
    "key_path_for",
    "load_key",
    "mac",
]

#: Environment variable naming the key file (else the key sits beside the database).
KEY_ENV = "SPG_RECORDS_KEY"

_KEY_BYTES = 32


def key_path_for(
    database: str | os.PathLike[str], environ: Mapping[str, str] | None = None
) -> Path:
    """The key file of ``database``: ``$SPG_RECORDS_KEY``, else ``<database>.key`` beside it."""
    env = os.environ if environ is None else environ
    configured = env.get(KEY_ENV)
    if configured:
        return Path(configured)
    path = Path(database)
    return path.with_name(path.name + ".key")


def create_private(path: Path) -> int:
    """Create ``path`` exclusively with mode ``0600`` and return its descriptor (open for writing).

    Raises
    ------
    FileExistsError
        If the file exists already (the caller decides what that means).
    """
    return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600)


def _read_key(path: Path) -> bytes:
    source = str(path)
    try:
        info = path.lstat()
    except OSError as exc:
        raise InputError(f"cannot read the records key: {exc.strerror}", source=source) from exc
    if not stat.S_ISREG(info.st_mode):
        raise InputError("the records key is not a regular file", source=source)
    if info.st_mode & 0o077:
        raise InputError(
            f"the records key is open to other users (mode {stat.S_IMODE(info.st_mode):04o}); "
            "it must be readable by its owner only: chmod 600",
            source=source,
        )
    with path.open("rb") as handle:
        text = handle.read(4 * _KEY_BYTES).strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != _KEY_BYTES:
        raise InputError(
            f"the records key must be {2 * _KEY_BYTES} hexadecimal digits", source=source
        )
    return key


def load_key(path: Path, *, create: bool) -> bytes | None:
    """Read the key at ``path``; create it (``0600``, random) if missing and ``create``.

    Parameters
    ----------
    path : pathlib.Path
        The key file (see :func:`key_path_for`).
    create : bool
        Create a new random key when the file does not exist.

    Returns
    -------
    bytes or None
        The 32-byte key, or ``None`` when there is none and ``create`` is false.

    Raises
    ------
    InputError
        Naming the file: not a regular file, open to other users, or not 64 hex digits.
    """
    if not path.exists() and not path.is_symlink():
        if not create:
            return None
        try:
            fd = create_private(path)
        except FileExistsError:
            return _read_key(path)  # another process created it first
        except OSError as exc:
            raise InputError(
                f"cannot create the records key: {exc.strerror}", source=str(path)
            ) from exc
        with os.fdopen(fd, "w", encoding="ascii") as handle:
            handle.write(secrets.token_hex(_KEY_BYTES) + "\n")
            handle.flush()
            os.fsync(handle.fileno())
    return _read_key(path)


def key_id(key: bytes) -> str:
    """A short public fingerprint of ``key`` (16 hex digits), recorded to name the key used."""
    return hashlib.sha256(b"spg records key id\x00" + key).hexdigest()[:16]


def mac(key: bytes, message: str) -> str:
    """HMAC-SHA256 (hex) of the UTF-8 ``message`` under ``key``."""
    return hmac.new(key, message.encode("utf-8"), hashlib.sha256).hexdigest()
