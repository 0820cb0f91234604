"""``spg console`` (the operator console in a browser) and ``spg users add`` (docs/CONSOLE.md).

``spg console`` serves the console on 127.0.0.1 (``--host`` other than the loopback needs
``--tls-cert`` and ``--tls-key``), prints its URL and, when the records hold no user yet, a
one-time setup token for the first admin.  The simulated room is the default, so a fresh
machine runs a whole simulated treatment in the browser.
"""

from __future__ import annotations

import contextlib
import ipaddress
import sys
from pathlib import Path
from typing import Annotated

import typer

from spg.cli._render import console, err_console
from spg.cli.app import app
from spg.errors import InputError

users_app = typer.Typer(help="Console users (therapist, physicist, admin).", no_args_is_help=True)
app.add_typer(users_app, name="users")

DbOption = Annotated[
    Path | None,
    typer.Option(
        "--db",
        help="Records database (default: $SPG_DB, else ./spg-records.sqlite).",
        dir_okay=False,
    ),
]


def check_bind(host: str, tls_cert: Path | None, tls_key: Path | None) -> bool:
    """Whether the console may listen on ``host``; returns True when it serves TLS.

    Raises
    ------
    InputError
        A host other than the loopback without both ``--tls-cert`` and ``--tls-key``, a
        certificate without its key (or the reverse), or a missing file.
    """
    if (tls_cert is None) != (tls_key is None):
        raise InputError("give both --tls-cert and --tls-key", field="--tls-cert")
    for path, option in ((tls_cert, "--tls-cert"), (tls_key, "--tls-key")):
        if path is not None and not path.is_file():
            raise InputError(f"no such file {path}", field=option)
    loopback = host == "localhost"
    with contextlib.suppress(ValueError):
        loopback = loopback or ipaddress.ip_address(host).is_loopback
    if not loopback and tls_cert is None:
        raise InputError(
            f"the console listens on {host} only over TLS: give --tls-cert and --tls-key "
            "(without them it binds to 127.0.0.1 only)",
            field="--host",
        )
    return tls_cert is not None


@app.command("console")
def console_command(
    config: Annotated[
        Path | None,
        typer.Option(
            "--config", help="room.toml (default: the fully simulated room).", dir_okay=False
        ),
    ] = None,
    db: DbOption = None,
    host: Annotated[str, typer.Option("--host", help="Address to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option("--port", help="Port to listen on.")] = 8765,
    tls_cert: Annotated[
        Path | None, typer.Option("--tls-cert", help="TLS certificate (PEM).", dir_okay=False)
    ] = None,
    tls_key: Annotated[
        Path | None, typer.Option("--tls-key", help="TLS private key (PEM).", dir_okay=False)
    ] = None,
    plan: Annotated[
        list[Path] | None,
        typer.Option("--plan", help="A patient's plan file to offer (repeat).", dir_okay=False),
    ] = None,
    calibrations: Annotated[
        Path | None,
        typer.Option(
            "--calibrations",
            help="Stations' parameter files (default: spg-calibrations/ beside the database).",
            file_okay=False,
        ),
    ] = None,
    seed: Annotated[int, typer.Option("--sim-seed", help="Seed of the simulated room.")] = 0,
    on_disconnect: Annotated[
        str,
        typer.Option(
            "--on-disconnect",
            help="hold (default) or continue: what losing every console connection with the "
            "beam on does.",
        ),
    ] = "hold",
    session_hours: Annotated[
        float, typer.Option("--session-hours", help="How long a login lasts, hours.")
    ] = 8.0,
    igtl_port: Annotated[
        int | None,
        typer.Option(
            "--igtl-port",
            help="Serve OpenIGTLink while monitoring on this port (default: room.toml's [igtl]; "
            "off when neither is given).",
        ),
    ] = None,
) -> None:
    """Serve the operator console in a browser (docs/CONSOLE.md)."""
    import uvicorn

    from spg.config import IGTLConfig, load_config
    from spg.console.app import create_app
    from spg.console.server import ConsoleServer, ConsoleSettings
    from spg.console.treatment import DisconnectPolicy
    from spg.store import default_database, local_directory

    tls = check_bind(host, tls_cert, tls_key)
    if not 1 <= port <= 65535:
        raise InputError(f"a port is 1-65535, got {port}", field="--port")
    try:
        policy = DisconnectPolicy(on_disconnect)
    except ValueError:
        raise InputError("expected hold or continue", field="--on-disconnect") from None
    if not session_hours > 0:
        raise InputError("must be positive", field="--session-hours")
    room_config = load_config(config)
    igtl = room_config.igtl
    if igtl_port is not None:
        if not 0 < igtl_port < 65536:
            raise InputError(f"{igtl_port} is not a TCP port", field="--igtl-port")
        igtl = IGTLConfig(port=igtl_port, host=igtl.host if igtl is not None else "127.0.0.1")
    database = db if db is not None else default_database()
    settings = ConsoleSettings(
        database=database,
        calibration_dir=calibrations
        if calibrations is not None
        else local_directory(database, "spg-calibrations"),
        plan_files=tuple(plan or ()),
        seed=seed,
        session_ttl_s=session_hours * 3600.0,
        on_disconnect=policy,
        igtl=igtl,
    )
    server = ConsoleServer(room_config, settings)
    try:
        scheme = "https" if tls else "http"
        shown = f"[{host}]" if ":" in host else host
        console.print(
            f"SPG console: {scheme}://{shown}:{port}/  (API: {scheme}://{shown}:{port}/docs)"
        )
        if server.igtl is not None:
            console.print(f"OpenIGTLink while monitoring: port {server.igtl.port}")
        if server.setup_token is not None:
            console.print(
                f"No users yet: create the first admin in the browser with the one-time setup "
                f"token {server.setup_token}"
            )
        uvicorn.run(
            create_app(server, secure_cookies=tls),
            host=host,
            port=port,
            ssl_certfile=str(tls_cert) if tls_cert else None,
            ssl_keyfile=str(tls_key) if tls_key else None,
            log_level="warning",
        )
    finally:
        server.close()


@users_app.command("add")
def users_add_command(
    name: Annotated[str, typer.Argument(help="The user's name.")],
    role: Annotated[str, typer.Option("--role", help="therapist, physicist or admin.")],
    password_stdin: Annotated[
        bool, typer.Option("--password-stdin", help="Read the password from standard input.")
    ] = False,
    db: DbOption = None,
) -> None:
    """Create a console user (or give an existing one a new role and password)."""
    from spg.console.users import Role, UserDirectory
    from spg.store import RecordStore, default_database

    parsed = Role.parse(role)
    if password_stdin:
        password = sys.stdin.readline().rstrip("\r\n")
    else:
        password = typer.prompt("Password", hide_input=True, confirmation_prompt=True)
    database = db if db is not None else default_database()
    with RecordStore.open(database) as store:
        UserDirectory(store).add_user(name, parsed, password, by="spg users add")
        store.record_operator_action(
            operator="spg command line",
            action="users: user added",
            detail={"name": name, "role": role},
        )
    err_console.print(f"user {name} ({parsed.value}) recorded in {database}")
