"""One session per room, one writer per device: exclusive locks held for the length of a stage.

Two ``spg monitor`` runs on one records database and one relay would both raise the permit; two
``spg position --yes`` would both move the chair.  So every stage command takes, before it opens
any device, an exclusive lock on

- the **room**: its records database (the session of a room lives in it);
- the **chair**, when it is a real one: its serial port;
- the **permit relay**, when it is a real one: its Modbus address or serial port.

A lock is a small file in the lock directory (``$SPG_LOCK_DIR``, else ``spg-locks`` in the
system's temporary directory), held with ``flock(LOCK_EX | LOCK_NB)``.  The kernel releases it
when the holder's process ends however it ends (even ``kill -9``), so a lock of a dead process
is never in the way: the next session finds the old holder's note, says it was stale, and takes
over.  A second live session is refused with :class:`SessionBusy`, naming the holder's process,
user and start time.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import fcntl
import getpass
import hashlib
import json
import os
import re
import socket
import sys
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import ExitStack, contextmanager
from pathlib import Path

from spg.config import (
    ModbusInterlockConfig,
    RoomConfig,
    SerialChairConfig,
    SerialInterlockConfig,
)
from spg.errors import SPGError

__all__ = [
    "LOCK_DIR_ENV",
    "Holder",
    "SessionBusy",
    "StageLock",
    "lock_dir",
    "room_lock_names",
    "stage_locks",
]

#: Environment variable naming the lock directory.
LOCK_DIR_ENV = "SPG_LOCK_DIR"


class SessionBusy(SPGError):
    """Another live SPG session holds the room or one of its devices."""


@dataclasses.dataclass(frozen=True)
class Holder:
    """Who holds (or held) a lock, as its note in the lock file says."""

    pid: int
    user: str
    host: str
    since: str
    command: str
    what: str

    def describe(self) -> str:
        """``pid 1234 (user op on host, since …: spg monitor)``."""
        return (
            f"pid {self.pid} (user {self.user} on {self.host}, since {self.since}: {self.command})"
        )


def lock_dir(environ: Mapping[str, str] | None = None) -> Path:
    """The lock directory: ``$SPG_LOCK_DIR``, else ``<tmp>/spg-locks`` (created sticky, 1777)."""
    env = os.environ if environ is None else environ
    configured = env.get(LOCK_DIR_ENV)
    if configured:
        return Path(configured)
    return Path(tempfile.gettempdir()) / "spg-locks"


def _slug(text: str) -> str:
    readable = re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")[:40]
    digest = hashlib.sha256(text.encode("utf-8")).hexdigest()[:10]
    return f"{readable}-{digest}"


def room_lock_names(config: RoomConfig, database: Path | str) -> dict[str, str]:
    """The locks a stage in ``config``'s room on ``database`` needs: file name → what it guards.

    An SQLite file is one room's session.  A server database (a URL) is shared by the clinic's
    rooms, so there the session is the room: ``config.name`` on that database.
    """
    if isinstance(database, str) and "://" in database:
        where = re.sub(r"//[^@/]*@", "//", database)  # no user or password in file notes
        resolved = f"{config.name} on {where}"
    else:
        resolved = str(Path(os.path.abspath(database)))
    names = {f"room-{_slug(resolved)}.lock": f"the room of records {resolved}"}
    chair = config.chair
    if isinstance(chair, SerialChairConfig):
        names[f"chair-{_slug(chair.port)}.lock"] = f"the chair on {chair.port}"
    relay = config.interlock
    if isinstance(relay, ModbusInterlockConfig):
        where = f"{relay.host}:{relay.port} unit {relay.unit} coil {relay.coil}"
        names[f"relay-{_slug(where)}.lock"] = f"the permit relay at {where}"
    elif isinstance(relay, SerialInterlockConfig):
        where = f"{relay.port} address {relay.address} channel {relay.channel}"
        names[f"relay-{_slug(where)}.lock"] = f"the permit relay on {where}"
    return names


def _read_note(path: Path, what: str) -> Holder | None:
    try:
        with path.open("rb") as handle:
            body = json.loads(handle.read(4096) or b"null")
        return Holder(
            int(body["pid"]),
            str(body["user"]),
            str(body["host"]),
            str(body["since"]),
            str(body["command"]),
            what,
        )
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class StageLock:
    """One held lock; release with :meth:`release` (or by ending the process)."""

    def __init__(self, path: Path, fd: int, what: str, stale: Holder | None) -> None:
        self.path = path
        self.what = what
        self.stale = stale
        self._fd: int | None = fd

    @classmethod
    def acquire(cls, path: Path, what: str, command: str) -> StageLock:
        """Take the lock at ``path`` or raise :class:`SessionBusy` naming its holder."""
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise SessionBusy(f"cannot create the lock {path} for {what}: {exc.strerror}") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            holder = _read_note(path, what)
            who = holder.describe() if holder is not None else "another process"
            raise SessionBusy(
                f"{what} is in use by another SPG session: {who}; wait until it ends (lock {path})"
            ) from None
        previous = _read_note(path, what)
        stale = previous if previous is not None and previous.pid != os.getpid() else None
        note = {
            "pid": os.getpid(),
            "user": getpass.getuser(),
            "host": socket.gethostname(),
            "since": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "command": command,
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(note).encode("utf-8"), 0)
        return cls(path, fd, what, stale)

    def release(self) -> None:
        """Release the lock and clear the note: only a holder that died leaves one behind."""
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def _command_line() -> str:
    argv = [Path(sys.argv[0]).name, *sys.argv[1:]] if sys.argv else ["spg"]
    return " ".join(argv)[:200]


@contextmanager
def stage_locks(
    config: RoomConfig,
    database: Path | str,
    *,
    directory: Path | None = None,
    command: str | None = None,
) -> Iterator[list[StageLock]]:
    """Hold the room's and its devices' locks for the length of a stage.

    Parameters
    ----------
    config : RoomConfig
        The room (its real chair and relay get their own locks).
    database : pathlib.Path or str
        The records database: a file (the room's session) or a URL (see
        :func:`room_lock_names`).
    directory : pathlib.Path, optional
        The lock directory (default :func:`lock_dir`).
    command : str, optional
        What to write in the holder's note (default: this process's command line).

    Yields
    ------
    list of StageLock
        The held locks; ``lock.stale`` names a dead previous holder that was taken over.

    Raises
    ------
    SessionBusy
        A live session holds one of the locks; the message names it (pid, user, since).
    """
    where = directory if directory is not None else lock_dir()
    try:
        if not where.is_dir():
            where.mkdir(parents=True, exist_ok=True)
            if directory is None:
                where.chmod(0o1777)  # shared by every user, like /tmp
    except OSError as exc:
        raise SessionBusy(f"cannot create the lock directory {where}: {exc.strerror}") from exc
    text = command if command is not None else _command_line()
    held: list[StageLock] = []
    with ExitStack() as stack:
        for name, what in sorted(room_lock_names(config, database).items()):
            lock = StageLock.acquire(where / name, what, text)
            stack.callback(lock.release)
            held.append(lock)
        yield held


def stale_note(locks: list[StageLock]) -> list[str]:
    """One line per lock taken over from a dead process, for the operator."""
    lines = []
    for lock in locks:
        if lock.stale is not None and not _alive(lock.stale.pid):
            lines.append(
                f"{lock.what}: the previous session, {lock.stale.describe()}, had ended "
                "without releasing it (stale lock taken over)"
            )
    return lines
