"""A throw-away PostgreSQL server for the tests and the benchmark, started from the binaries.

The server runs in a temporary directory on a free loopback port, with its socket in that
directory, and is torn down (``pg_ctl stop -m immediate``, directory removed) when the fixture
ends.  ``initdb`` refuses to run as root, so as root every server command runs as the
``postgres`` user (``runuser -u postgres --``).  The binaries are found on ``PATH``, through
``pg_config --bindir``, or in Debian's ``/usr/lib/postgresql/<version>/bin``.
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["PostgresServer", "find_binaries", "running_server"]


def find_binaries() -> Path | None:
    """The directory holding ``initdb`` and ``pg_ctl``, or ``None`` when PostgreSQL is absent."""
    on_path = shutil.which("initdb")
    if on_path and shutil.which("pg_ctl"):
        return Path(on_path).parent
    if shutil.which("pg_config"):
        found = subprocess.run(
            ["pg_config", "--bindir"], capture_output=True, text=True, check=False
        ).stdout.strip()
        if found and (Path(found) / "initdb").exists():
            return Path(found)
    candidates = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), reverse=True)
    return Path(candidates[0]).parent if candidates else None


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class PostgresServer:
    """A running server; :meth:`create_database` gives each test a database of its own."""

    def __init__(self, bindir: Path, root: Path, port: int, as_user: list[str]) -> None:
        self.bindir = bindir
        self.root = root
        self.port = port
        self._as_user = as_user
        self._databases = 0
        self._template: str | None = None

    def url(self, database: str = "postgres") -> str:
        """The URL of ``database`` on this server (user ``spg``, no password)."""
        return f"postgresql://spg@127.0.0.1:{self.port}/{database}"

    def create_database(self, prefix: str = "spg_test", *, migrated: bool = False) -> str:
        """Create a database and return its URL.

        Parameters
        ----------
        prefix : str
            Start of the database's name.
        migrated : bool
            Copy a record store already migrated to head (one ``store.migrated`` audit entry),
            which saves each test the migration; else the database is empty.
        """
        import psycopg

        template = ""
        if migrated:
            if self._template is None:
                from spg.store import RecordStore

                url = self.create_database("spg_template")
                RecordStore.open(url).close()
                self._template = url.rsplit("/", 1)[1]
            template = f' TEMPLATE "{self._template}"'
        self._databases += 1
        name = f"{prefix}_{os.getpid()}_{self._databases}"
        with psycopg.connect(
            f"host=127.0.0.1 port={self.port} user=spg dbname=postgres", autocommit=True
        ) as admin:
            admin.execute(f'CREATE DATABASE "{name}"{template}')
        return self.url(name)

    def run(self, *args: str) -> subprocess.CompletedProcess[str]:
        """Run one server binary (as the ``postgres`` user when we are root)."""
        command = [*self._as_user, str(self.bindir / args[0]), *args[1:]]
        return subprocess.run(command, capture_output=True, text=True, check=True, timeout=120)


@contextlib.contextmanager
def running_server(*, durable: bool = False) -> Iterator[PostgresServer]:
    """Start a server for the duration of the block.

    Parameters
    ----------
    durable : bool
        Keep ``fsync`` on (for the benchmark, which compares with SQLite's ``synchronous=FULL``);
        the tests turn it off, since they never crash the machine.
    """
    bindir = find_binaries()
    if bindir is None:
        raise FileNotFoundError("no PostgreSQL server binaries (initdb, pg_ctl) found")
    as_user = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
    root = Path(tempfile.mkdtemp(prefix="spg-pg-"))
    if as_user:
        shutil.chown(root, "postgres", "postgres")
    server = PostgresServer(bindir, root, _free_port(), as_user)
    data = root / "data"
    server.run("initdb", "-D", str(data), "-U", "spg", "-A", "trust", "-E", "UTF8", "--no-sync")
    options = f"-p {server.port} -k {root} -c listen_addresses=127.0.0.1"
    if not durable:
        options += " -c fsync=off -c synchronous_commit=off -c full_page_writes=off"
    try:
        server.run("pg_ctl", "-D", str(data), "-o", options, "-l", str(root / "log"), "-w", "start")
        yield server
    finally:
        with contextlib.suppress(subprocess.SubprocessError, OSError):
            server.run("pg_ctl", "-D", str(data), "-m", "immediate", "-w", "stop")
        shutil.rmtree(root, ignore_errors=True)
